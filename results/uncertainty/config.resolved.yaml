name: uncertainty
description: 'Model uncertainty: the paper''s gains (mu = 0.2) under finite-time, hyperexponential and
  linear feedback on a perturbed plant: the last row of A perturbed uniformly in a box of half-width scale
  x 1 (scale 0 to 2, one sample per seed) and the input gain from 0.5 to 2; exact V and Remark 1''s solver
  (Vmin = 1e-6).'
plant:
  n: 3
  uncertainty:
    box:
    - [0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0]
    - [1.0, 1.0, 1.0]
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
  seeds: [0, 1, 2, 3, 4, 5, 6, 7]
  noise_power: [0.0]
  noise_sample_time: [0.001]
  delay: [0.0]
  sampling_period: [0.001]
  v_min: [1.0e-06]
  uncertainty_scale: [0.0, 0.25, 0.5, 1.0, 2.0]
  input_gain: [0.5, 0.8, 1.0, 1.25, 2.0]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 400, traces: 3, trace_points: 500}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: 1f8845e52843caa6,
  source: configs/uncertainty.yaml}
