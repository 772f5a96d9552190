name: integral_servo
description: 'Integral action on the DC-motor servo (LMIHypC design, mu = 0.5, |K| <= 30, canonical coordinates):
  finite-time, hyperexponential and linear feedback without and with integral action, under a constant
  matched voltage disturbance 0 to 1 V, a 0.05 Hz sinusoidal one of amplitude 0 or 0.3 V, measurement
  noise of power 0 or 1e-10 (sample time 1 ms) and saturation |u| <= 24 V or none; exact V.'
plant:
  n: 3
  A:
  - [0.0, 1.0, 0.0]
  - [0.0, -10.0, 1.0]
  - [0.0, -0.02, -2.0]
  B:
  - [0.0]
  - [0.0]
  - [2.0]
  uncertainty: {}
design:
- lmi: hyperexponential
  mu: [0.5]
  gain_bound: 30.0
controllers: [linear, finite_time, hyperexponential]
solvers:
- {kind: exact, method: newton, iterations: 4}
simulation:
  dt: 0.001
  horizon: 30.0
  integrator: [euler]
  sampling: [lyapunov]
  integral: [true, false]
  precision: float64
grid:
  x0:
  - [1.0, 0.0, 0.0]
  seeds: [0]
  noise_power: [0.0, 1.0e-10]
  noise_sample_time: [0.001]
  delay: [0.0]
  sampling_period: [0.001]
  v_min: [1.0e-06]
  input_disturbance: [0.0, 0.1, 0.3, 1.0]
  input_disturbance_amplitude: [0.0, 0.3]
  input_disturbance_frequency: [0.05]
  u_max: [.inf, 24.0]
metrics:
  tail_window: 5.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 32, traces: 2, trace_points: 300}
provenance:
  hyperjax_version: 0.1.0
  jax_version: 0.10.2
  device: 'cpu: cpu'
  x64: true
  config_hash: 03fa05a6b647af05
  source: configs/integral_servo.yaml
  canonical_form:
    indices: [3]
    input_order: [1]
    cond_T: 101.99
