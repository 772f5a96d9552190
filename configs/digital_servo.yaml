# Digital implementation on the DC-motor position servo (configs/servo.yaml's motor and
# design): the control computed every h seconds and held, by the explicit scheme (zoh) and
# the two implicit discretisations, which act in the controller's canonical coordinates
# (z = T^-1 x, u = F z + G v with the chain's A_c, B_c as the scheme's model,
# hyperjax.engine.implementations). The motor is integrated exactly under the held input
# (dt = 1 ms); noise is band-limited white noise held for 1 ms.
#   hyperjax sweep configs/digital_servo.yaml --out results/digital_servo
name: digital_servo
description: >-
  Digital implementation on the DC-motor servo (open-loop poles 0, -2.0, -10.0): one LMIHypC
  design (mu = 0.5, |K| <= 30) under finite-time, hyperexponential and linear feedback in
  canonical coordinates, implemented explicitly (zoh), semi-implicitly and implicitly,
  sampling period h from 1 ms to 0.1 s (7 levels), without and with measurement noise; exact
  V, exact integration of the motor under the held input; the chattering index, tail |u|,
  tail |x_i| and time to numerical zero.
plant:
  A: [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]]
  B: [[0], [0], [2]]
  C: [[1, 0, 0]]
design: {lmi: hyperexponential, mu: 0.5, gain_bound: 30}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
simulation:
  dt: 0.001
  horizon: 5.0
  integrator: exact
  sampling: [zoh, semi_implicit, implicit]
grid:
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]
  seeds: 2
  noise_power: [0, 1.0e-8]
  noise_sample_time: 0.001
  sampling_period: [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1]
metrics:
  tail_window: 1.0
  eps: [1.0e-2, 1.0e-4, 1.0e-6]
  divergence_bound: 1.0e6
  optional: [chattering_index, tail_amplitude, tail_max_abs_u, zero_time]
  # bisect each held implementation's largest sampling period with tail max |x| <= 1e-4
  sampling_margin: true
outputs: {chunk_size: 168, traces: 2, trace_points: 250}
