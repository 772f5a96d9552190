# Upgrading a linear controller the user already has (the HCS Toolbox's lpc2hpc): the LQR gain
# of the cart-pole of configs/cartpole.yaml (Q = diag(1, 1, 10, 1), R = 1, from
# scipy.linalg.solve_continuous_are; u = K x, closed-loop poles -5.56, -4.06, -0.79 +- 0.49i),
# turned into the finite-time and hyperexponential ILF laws at mu = 0.2 and 0.5
# (hyperjax.design.upgrade). The upgraded laws equal u = K x on the level set x'Px = 1, which P's
# scale places so that the ball |x| <= 0.05 touches it: both initial states start outside it
# (x'Px = 3.5 and 7.3), where HE is the LQR law itself. Admissible degrees for this K: (0, 1].
#   hyperjax sweep configs/upgrade.yaml --out results/upgrade
name: upgrade
description: >-
  A user's LQR gain on the linearised upright cart-pole (Q = diag(1, 1, 10, 1), R = 1), kept as
  the linear controller and upgraded to finite-time and hyperexponential ILF control at mu = 0.2
  and 0.5 (certified P for A + BK with HP + PH > 0, level set touching |x| = 0.05), from a pole
  tilted by 0.1 rad and a cart offset by 0.5 m, against measurement noise and input delay;
  exact V and Remark 1's solver (Vmin = 1e-6).
plant:
  A: [[0, 1, 0, 0], [0, 0, -0.981, 0], [0, 0, 0, 1], [0, 0, 21.582, 0]]
  B: [[0], [1], [0], [-2]]
  C: [[1, 0, 0, 0], [0, 0, 1, 0]]
design:
  upgrade:
    K: [[1.0, 2.2453475183581975, 30.614976770557895, 6.7231180960650505]]
    radius: 0.05
  mu: [0.2, 0.5]
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 10.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]
  x0: [[0.0, 0.0, 0.1, 0.0], [0.5, 0.0, 0.0, 0.0]]
  seeds: 3
  noise_power: [0, 1.0e-6]
  noise_sample_time: 0.001
  delay: [0, 0.02]
metrics: {tail_window: 1.0}
outputs: {chunk_size: 48, traces: 2, trace_points: 400}
