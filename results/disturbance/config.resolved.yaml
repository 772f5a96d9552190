name: disturbance
description: 'Disturbances: the paper''s gains (mu = 0.2) under finite-time, hyperexponential and linear
  feedback, with a matched input disturbance (constant 0 to 1, a 1 Hz sinusoid of amplitude 0 to 1, band-limited
  noise of power 0 to 1e-3 with sample time 10 ms) and a 1 Hz state disturbance along x2 of amplitude
  0 to 0.3; exact V and Remark 1''s solver (Vmin = 1e-6).'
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
  seeds: [0, 1, 2]
  noise_power: [0.0]
  noise_sample_time: [0.001]
  delay: [0.0]
  sampling_period: [0.001]
  v_min: [1.0e-06]
  input_disturbance: [0.0, 0.1, 0.3, 1.0]
  input_disturbance_amplitude: [0.0, 0.3, 1.0]
  input_disturbance_frequency: [1.0]
  input_disturbance_noise_power: [0.0, 0.0001, 0.001]
  input_disturbance_noise_sample_time: [0.01]
  state_disturbance_amplitude: [0.0, 0.1, 0.3]
  state_disturbance_frequency: [1.0]
  state_disturbance_direction:
  - [0.0, 1.0, 0.0]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 648, traces: 3, trace_points: 500}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: 033fedcbebc939f0,
  source: configs/disturbance.yaml}
