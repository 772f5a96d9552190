# V-solver study: Remark 1's recurrent bisection, its floor Vmin (which caps the HE gain at
# l ~ ln(1/Vmin) but the FT gain at 1/Vmin, MATH.md point 3) and its STEP budget per update,
# against the exact solver; without noise and with noise power 1e-5.
#   hyperjax sweep configs/solver.yaml             # -> results/solver/report.md
name: solver
description: >-
  V solver: the paper's gains (mu = 0.2) under finite-time and hyperexponential feedback,
  Remark 1's solver with Vmin from 1e-3 to 1e-12 and 1 to 8 STEPs per update, against the
  exact solver; without noise and with noise power 1e-5 (5 seeds).
plant: {n: 3}
design: {preset: paper, mu: 0.2}
controllers: [finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1, 2, 4, 8]}
simulation: {dt: 0.001, horizon: 10.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-3, 1.0e-4, 1.0e-6, 1.0e-9, 1.0e-12]   # Remark 1's floor (paper solver rows only)
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]
  seeds: 5
  noise_power: [0, 1.0e-5]
metrics: {tail_window: 2.0}
outputs: {chunk_size: 512, traces: 2, trace_points: 500}
