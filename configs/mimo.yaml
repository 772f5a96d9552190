# A two-input plant with unequal controllability indices (3, 1): a third-order mechanical
# axis (x1' = x2, x2' = x3 + 0.5 x4, x3' = -x2 - 0.5 x3 + u1) coupled to a first-order
# actuator state x4' = -x4 + 0.2 u1 + u2. Open-loop poles 0, -0.25 +- 0.97i, -1.
# The controller works in the canonical form z = T^-1 x (chains of 3 and 1, weights
# q = (1 + 2 mu, 1 + mu, 1 | 1)), with K [2, 4] and u = F z + G v.
#   hyperjax sweep configs/mimo.yaml --out results/mimo
name: mimo
description: >-
  Two-input plant with controllability indices (3, 1) under finite-time, hyperexponential
  and linear feedback of one LMIHypC design for its block form (Theorem 5 with Y [2, 4], mu =
  0.5, |K|_2 <= 30), against measurement noise, input delay and a +-0.3 box on the coupling
  entries of A; exact V and Remark 1's solver (Vmin = 1e-6).
plant:
  A: [[0, 1, 0, 0], [0, 0, 1, 0.5], [0, -1, -0.5, 0], [0, 0, 0, -1]]
  B: [[0, 0], [0, 0], [1, 0], [0.2, 1]]
  uncertainty:
    box: [[0, 0, 0, 0], [0, 0, 0, 0.3], [0, 0.3, 0.3, 0], [0, 0, 0, 0.3]]
design: {lmi: hyperexponential, mu: 0.5, gain_bound: 30}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 5.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]
  x0: [[1.0, 0.0, 0.0, 0.5]]
  seeds: 3
  noise_power: [0, 1.0e-8, 1.0e-6]
  noise_sample_time: 0.001
  delay: [0, 0.005, 0.02]
  uncertainty_scale: [0, 1.0]
metrics: {tail_window: 1.0}
outputs: {chunk_size: 54, traces: 2, trace_points: 250}
