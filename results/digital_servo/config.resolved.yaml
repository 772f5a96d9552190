name: digital_servo
description: 'Digital implementation on the DC-motor servo (open-loop poles 0, -2.0, -10.0): one LMIHypC
  design (mu = 0.5, |K| <= 30) under finite-time, hyperexponential and linear feedback in canonical coordinates,
  implemented explicitly (zoh), semi-implicitly and implicitly, sampling period h from 1 ms to 0.1 s (7
  levels), without and with measurement noise; exact V, exact integration of the motor under the held
  input; the chattering index, tail |u|, tail |x_i| and time to numerical zero.'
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
  C:
  - [1.0, 0.0, 0.0]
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
  horizon: 5.0
  integrator: [exact]
  sampling: [zoh, semi_implicit, implicit]
  precision: float64
grid:
  x0:
  - [1.0, 0.0, 0.0]
  - [0.5, 0.0, 0.0]
  seeds: [0, 1]
  noise_power: [0.0, 1.0e-08]
  noise_sample_time: [0.001]
  delay: [0.0]
  sampling_period: [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1]
  v_min: [1.0e-06]
metrics:
  tail_window: 1.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
  optional: [chattering_index, tail_amplitude, tail_max_abs_u, zero_time]
  sampling_margin: true
outputs: {chunk_size: 168, traces: 2, trace_points: 250}
provenance:
  hyperjax_version: 0.1.0
  jax_version: 0.10.2
  device: 'cpu: cpu'
  x64: true
  config_hash: 10cf2ecde31595ea
  source: configs/digital_servo.yaml
  canonical_form:
    indices: [3]
    input_order: [1]
    cond_T: 101.99
