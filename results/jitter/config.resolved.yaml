name: jitter
description: 'Sampling jitter: the paper''s gains (mu = 0.2) under finite-time, hyperexponential and linear
  feedback, update period 10, 50 and 100 ms with jitter fraction 0 to 0.9, sampling only V (lyapunov)
  or holding the control (zoh); exact V and Remark 1''s solver (Vmin = 1e-6).'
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
  seeds: [0, 1, 2, 3, 4]
  noise_power: [0.0]
  noise_sample_time: [0.001]
  delay: [0.0]
  sampling_period: [0.01, 0.05, 0.1]
  v_min: [1.0e-06]
  sampling_jitter: [0.0, 0.25, 0.5, 0.9]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs:
  chunk_size: 120
  traces: 2
  trace_points: 500
  context_axes: [sampling_period]
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: aba6c4c6292eea51,
  source: configs/jitter.yaml}
