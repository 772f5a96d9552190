# Model-uncertainty study (the paper's open question "robustness with respect to
# uncertainties"): the simulated plant is (A + dA, B * input_gain) while the controller keeps
# the nominal design; dA = scale * U(-box, box), sampled per trajectory from its seed, in the
# last row of A (unmodelled feedback x3' = a31 x1 + a32 x2 + a33 x3 + u).
#   hyperjax sweep configs/uncertainty.yaml        # -> results/uncertainty/report.md
name: uncertainty
description: >-
  Model uncertainty: the paper's gains (mu = 0.2) under finite-time, hyperexponential and
  linear feedback on a perturbed plant: the last row of A perturbed uniformly in a box of
  half-width scale x 1 (scale 0 to 2, one sample per seed) and the input gain from 0.5 to 2;
  exact V and Remark 1's solver (Vmin = 1e-6).
plant:
  n: 3
  uncertainty:
    box: [[0, 0, 0], [0, 0, 0], [1.0, 1.0, 1.0]]
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 10.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]
  seeds: 8
  uncertainty_scale: [0, 0.25, 0.5, 1.0, 2.0]
  input_gain: [0.5, 0.8, 1.0, 1.25, 2.0]
metrics: {tail_window: 2.0}
outputs: {chunk_size: 400, traces: 3, trace_points: 500}
