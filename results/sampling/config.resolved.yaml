name: sampling
description: 'Sampling: the paper''s gains (mu = 0.2) under finite-time, hyperexponential and linear feedback,
  V (or control) sampling period from 1 ms to 0.5 s in both modes (only V sampled; control held), five
  initial states, no noise; exact V and Remark 1''s solver (Vmin = 1e-6, one STEP per update).'
plant:
  n: 3
  uncertainty: {}
design:
- preset: paper
  mu: [0.2]
controllers: [linear, finite_time, hyperexponential]
solvers:
- {kind: exact, method: newton, iterations: 4}
- kind: paper
  steps_per_update: [1]
  recursion: combined
simulation:
  dt: 0.001
  horizon: 10.0
  integrator: [euler]
  sampling: [lyapunov, zoh]
  precision: float64
grid:
  x0:
  - [1.0, 0.0, 0.0]
  - [0.5, 0.0, 0.0]
  - [0.0, 1.0, 0.0]
  - [0.0, 0.0, 1.0]
  - [-0.5, 0.5, 0.0]
  seeds: [0]
  noise_power: [0.0]
  noise_sample_time: [0.001]
  delay: [0.0]
  sampling_period: [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5]
  v_min: [1.0e-06]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 512, traces: 2, trace_points: 500}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: 116c17ac6bc6db6e,
  source: configs/sampling.yaml}
