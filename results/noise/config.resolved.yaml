name: noise
description: 'Measurement noise: the paper''s gains (mu = 0.2) under finite-time, hyperexponential and
  linear feedback, noise power from 1e-7 to 1e-3 at sample times 1 ms and 10 ms, exact V and Remark 1''s
  solver (Vmin = 1e-6, one STEP per update), 10 seeds.'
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
  sampling: [lyapunov]
  precision: float64
grid:
  x0:
  - [1.0, 0.0, 0.0]
  - [0.5, 0.0, 0.0]
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
  noise_power: [0.0, 1.0e-07, 1.0e-06, 1.0e-05, 0.0001, 0.001]
  noise_sample_time: [0.001, 0.01]
  delay: [0.0]
  sampling_period: [0.001]
  v_min: [1.0e-06]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 512, traces: 2, trace_points: 500}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: f8adce365f50000f,
  source: configs/noise.yaml}
