# Integral action on the DC-motor position servo (configs/servo.yaml's plant and design):
# finite-time, hyperexponential and linear feedback in canonical coordinates, without and with
# the PI law of hyperjax.core.integral (the integrator acts on the canonical input v, so it
# settles at -d / G), against a matched voltage disturbance: constant 0 to 1 V plus a slow
# 0.05 Hz sinusoid, with and without measurement noise and a saturation |u| <= 24 V.
#   hyperjax sweep configs/integral_servo.yaml --out results/integral_servo
name: integral_servo
description: >-
  Integral action on the DC-motor servo (LMIHypC design, mu = 0.5, |K| <= 30, canonical
  coordinates): finite-time, hyperexponential and linear feedback without and with integral
  action, under a constant matched voltage disturbance 0 to 1 V, a 0.05 Hz sinusoidal one of
  amplitude 0 or 0.3 V, measurement noise of power 0 or 1e-10 (sample time 1 ms) and
  saturation |u| <= 24 V or none; exact V.
plant:
  A: [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]]
  B: [[0], [0], [2]]
design: {lmi: hyperexponential, mu: 0.5, gain_bound: 30}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
simulation: {dt: 0.001, horizon: 30.0, integrator: euler, sampling: lyapunov, integral: [true, false]}
grid:
  x0: [[1.0, 0.0, 0.0]]
  seeds: 1
  input_disturbance: [0, 0.1, 0.3, 1.0]
  input_disturbance_amplitude: [0, 0.3]
  input_disturbance_frequency: [0.05]
  noise_power: [0, 1.0e-10]
  noise_sample_time: 0.001
  u_max: [.inf, 24.0]
metrics: {tail_window: 5.0, eps: [1.0e-2, 1.0e-4, 1.0e-6]}
outputs: {chunk_size: 32, traces: 2, trace_points: 300}
