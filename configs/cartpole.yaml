# Cart-pole linearised about the upright (fourth order, open-loop unstable): x = (cart
# position [m], cart speed [m/s], pole angle [rad], pole rate [rad/s]), input the force [N].
#   x'' = (u - m g theta) / M,  theta'' = ((M + m) g theta - u) / (M l),
#   M = 1 kg cart, m = 0.1 kg point mass on a massless rod of l = 0.5 m, g = 9.81 m/s^2:
#   open-loop poles 0, 0, +-4.65.
# The controller works in the canonical form z = T^-1 x (one chain of 4, hyperjax.core.canonical).
#   hyperjax sweep configs/cartpole.yaml --out results/cartpole
name: cartpole
description: >-
  Cart-pole linearised upright (open-loop poles 0, 0, +-4.65) under finite-time,
  hyperexponential and linear feedback of one LMIHypC design (Theorem 5, mu = 0.5, |K| <= 30)
  in canonical coordinates, from a pole tilted by 0.1 rad, against measurement noise, input
  delay and a +-20 % box on the gravity terms; exact V and Remark 1's solver (Vmin = 1e-6).
plant:
  A: [[0, 1, 0, 0], [0, 0, -0.981, 0], [0, 0, 0, 1], [0, 0, 21.582, 0]]
  B: [[0], [1], [0], [-2]]
  C: [[1, 0, 0, 0], [0, 0, 1, 0]]
  uncertainty:
    box: [[0, 0, 0, 0], [0, 0, 0.2, 0], [0, 0, 0, 0], [0, 0, 4.3, 0]]
design: {lmi: hyperexponential, mu: 0.5, gain_bound: 30}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 5.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]
  x0: [[0.0, 0.0, 0.1, 0.0]]
  seeds: 3
  noise_power: [0, 1.0e-8, 1.0e-6]
  noise_sample_time: 0.001
  delay: [0, 0.005, 0.02]
  uncertainty_scale: [0, 1.0]
metrics: {tail_window: 1.0}
outputs: {chunk_size: 54, traces: 2, trace_points: 250}
