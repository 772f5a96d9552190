# Integral action on the chain of three integrators (issue 23): the paper's gains (mu = 0.2)
# under finite-time, hyperexponential and linear feedback, each without and with the PI law of
# hyperjax.core.integral (u = u_P + v, v' = u_i, Ki = -B'P, conditional integration under
# saturation), against a matched input disturbance: constant 0 to 1, plus a ramp of 0.01 per
# s and a slow 0.05 Hz sinusoid, with and without measurement noise and a saturation |u| <= 3.
#   hyperjax sweep configs/integral.yaml --out results/integral
# The servo's counterpart is configs/integral_servo.yaml.
name: integral
description: >-
  Integral action on the chain (n = 3, the paper's gains, mu = 0.2): finite-time,
  hyperexponential and linear feedback without and with integral action, under a constant
  matched disturbance 0 to 1, a ramp of slope 0 or 0.01 per s, a 0.05 Hz sinusoidal one of
  amplitude 0 or 0.3, measurement noise of power 0 or 1e-10 (sample time 1 ms) and saturation
  |u| <= 3 or none; exact V.
plant: {n: 3}
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
simulation: {dt: 0.001, horizon: 30.0, integrator: euler, sampling: lyapunov, integral: [true, false]}
grid:
  x0: [[1.0, 0.0, 0.0]]
  seeds: 1
  input_disturbance: [0, 0.1, 0.3, 1.0]
  input_disturbance_slope: [0, 0.01]
  input_disturbance_amplitude: [0, 0.3]
  input_disturbance_frequency: [0.05]
  noise_power: [0, 1.0e-10]
  noise_sample_time: 0.001
  u_max: [.inf, 3.0]
metrics: {tail_window: 5.0, eps: [1.0e-2, 1.0e-4, 1.0e-6]}
outputs: {chunk_size: 32, traces: 2, trace_points: 300}
