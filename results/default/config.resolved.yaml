name: default
description: 'Quick study: the paper''s Example 2 (n = 3, P and K of Example 1, mu = 0.2) under finite-time,
  hyperexponential and (as a reference) linear feedback, against measurement noise power, input delay
  and V sampling period, with the exact V solver and with Remark 1''s recurrent bisection (Vmin = 1e-6,
  one STEP per update).'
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
  seeds: [0, 1, 2, 3, 4]
  noise_power: [0.0, 1.0e-06, 1.0e-05, 0.0001]
  noise_sample_time: [0.001]
  delay: [0.0, 0.01, 0.05]
  sampling_period: [0.001, 0.01, 0.1]
  v_min: [1.0e-06]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 180, traces: 3, trace_points: 300}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: 56c59986f4b2e63e,
  source: configs/default.yaml}
