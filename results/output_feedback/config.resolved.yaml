name: output_feedback
description: 'Chain of 3 integrators observed from y = x1: finite-time, hyperexponential and linear control
  (the paper''s P, K, mu = 0.5; explicit digital controller, zoh) fed the state or an observer''s estimate
  (Luenberger, homogeneous finite-time nu = -0.2 with explicit and implicit updates, nearly fixed-time
  nu = -0.2 / 0.2, and the experimental hyperexponential one, the dual of Theorem 5: nu = -0.2 inside
  |e| < 1, linear beyond), all observers designed at rate 3 by the dual LMI, under output noise (t_c =
  1 ms), an input delay and two sampling periods.'
plant:
  n: 3
  C:
  - [1.0, 0.0, 0.0]
  uncertainty: {}
design:
- preset: paper
  mu: [0.5]
controllers: [linear, finite_time, hyperexponential]
solvers:
- {kind: exact, method: newton, iterations: 4}
observers:
- {kind: state, rate: 2.0, update: explicit}
- {kind: luenberger, rate: 3.0, update: exact}
- {kind: homogeneous, nu: -0.2, rate: 3.0, update: explicit}
- {kind: homogeneous, nu: -0.2, rate: 3.0, update: implicit}
- {kind: fixed_time, nu: -0.2, nu_far: 0.2, rate: 3.0, update: implicit}
- {kind: hyperexponential, nu: -0.2, rate: 3.0, update: implicit}
simulation:
  dt: 0.001
  horizon: 10.0
  integrator: [exact]
  sampling: [zoh]
  precision: float64
grid:
  x0:
  - [1.0, 0.0, 0.0]
  seeds: [0, 1, 2]
  noise_power: [0.0, 1.0e-14, 1.0e-12, 1.0e-10, 1.0e-08]
  noise_sample_time: [0.001]
  delay: [0.0, 0.01]
  sampling_period: [0.001, 0.01]
  v_min: [1.0e-06]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 60, traces: 2, trace_points: 250}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: b9784a13750baf81,
  source: configs/output_feedback.yaml}
