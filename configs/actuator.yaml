# Actuator study: saturation |u| <= u_max, uniform quantisers on the measurement (q_y) and on
# the control (q_u), and a first-order actuator tau_a u_a' = u - u_a (unmodelled fast
# dynamics).
#   hyperjax sweep configs/actuator.yaml           # -> results/actuator/report.md
name: actuator
description: >-
  Actuator limits: the paper's gains (mu = 0.2) under finite-time, hyperexponential and
  linear feedback with saturation u_max from none to 1, measurement quantum q_y from 0 to
  1e-2, control quantum q_u from 0 to 0.1 and an actuator time constant from 0 to 50 ms;
  exact V and Remark 1's solver (Vmin = 1e-6).
plant: {n: 3}
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 10.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]
  u_max: [.inf, 20.0, 5.0, 2.0, 1.0]
  quantization_y: [0, 1.0e-4, 1.0e-3, 1.0e-2]
  quantization_u: [0, 0.01, 0.1]
  actuator_lag: [0, 0.005, 0.02, 0.05]
metrics: {tail_window: 2.0}
outputs: {chunk_size: 480, traces: 3, trace_points: 500}
