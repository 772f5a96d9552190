# DC-motor position servo (third order, a real open-loop pole), the first plant beyond the
# chain: states x = (angle [rad], speed [rad/s], current [A]), input the armature voltage [V].
#   J w' = K_t i - b w,  L i' = -R i - K_e w + u,  with J = 0.01, b = 0.1, K_t = K_e = 0.01,
#   R = 1, L = 0.5: open-loop poles 0, -2.0025 and -9.9975.
# The controller works in the canonical form z = T^-1 x (one chain of 3, hyperjax.core.canonical)
# with u = F z + G v; noise, delay and model uncertainty act on the real motor.
#   hyperjax sweep configs/servo.yaml --out results/servo
name: servo
description: >-
  DC-motor position servo (x = angle, speed, current; open-loop poles 0, -2.0, -10.0) under
  finite-time, hyperexponential and linear feedback of one LMIHypC design (Theorem 5, mu =
  0.5, |K| <= 30) in canonical coordinates, against measurement noise, input delay and a
  +-20 % box on the motor's electrical and mechanical coefficients; exact V and Remark 1's
  solver (Vmin = 1e-6).
plant:
  A: [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]]
  B: [[0], [0], [2]]
  C: [[1, 0, 0]]
  uncertainty:
    box: [[0, 0, 0], [0, 2.0, 0.2], [0, 0.004, 0.4]]
design: {lmi: hyperexponential, mu: 0.5, gain_bound: 30}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 5.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]
  x0: [[1.0, 0.0, 0.0]]
  seeds: 3
  noise_power: [0, 1.0e-8, 1.0e-6]
  noise_sample_time: 0.001
  delay: [0, 0.005, 0.02]
  uncertainty_scale: [0, 1.0]
metrics: {tail_window: 1.0}
outputs: {chunk_size: 54, traces: 2, trace_points: 250}
