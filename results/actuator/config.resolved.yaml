name: actuator
description: 'Actuator limits: the paper''s gains (mu = 0.2) under finite-time, hyperexponential and linear
  feedback with saturation u_max from none to 1, measurement quantum q_y from 0 to 1e-2, control quantum
  q_u from 0 to 0.1 and an actuator time constant from 0 to 50 ms; exact V and Remark 1''s solver (Vmin
  = 1e-6).'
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
  seeds: [0]
  noise_power: [0.0]
  noise_sample_time: [0.001]
  delay: [0.0]
  sampling_period: [0.001]
  v_min: [1.0e-06]
  u_max: [.inf, 20.0, 5.0, 2.0, 1.0]
  quantization_y: [0.0, 0.0001, 0.001, 0.01]
  quantization_u: [0.0, 0.01, 0.1]
  actuator_lag: [0.0, 0.005, 0.02, 0.05]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 480, traces: 3, trace_points: 500}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: 85da9269b2641833,
  source: configs/actuator.yaml}
