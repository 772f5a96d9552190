name: solver
description: 'V solver: the paper''s gains (mu = 0.2) under finite-time and hyperexponential feedback,
  Remark 1''s solver with Vmin from 1e-3 to 1e-12 and 1 to 8 STEPs per update, against the exact solver;
  without noise and with noise power 1e-5 (5 seeds).'
plant:
  n: 3
  uncertainty: {}
design:
- preset: paper
  mu: [0.2]
controllers: [finite_time, hyperexponential]
solvers:
- {kind: exact, method: newton, iterations: 4}
- kind: paper
  steps_per_update: [1, 2, 4, 8]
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
  seeds: [0, 1, 2, 3, 4]
  noise_power: [0.0, 1.0e-05]
  noise_sample_time: [0.001]
  delay: [0.0]
  sampling_period: [0.001]
  v_min: [0.001, 0.0001, 1.0e-06, 1.0e-09, 1.0e-12]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 512, traces: 2, trace_points: 500}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: 22caa5cc4edebb38,
  source: configs/solver.yaml}
