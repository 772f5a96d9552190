# Default quick study (the README's main job): finite-time vs hyperexponential under noise,
# delay and V sampling, with the paper's gains. Finishes within 3 minutes on 2 CPU cores.
#   hyperjax sweep configs/default.yaml            # -> results/default/report.md
name: default
description: >-
  Quick study: the paper's Example 2 (n = 3, P and K of Example 1, mu = 0.2) under
  finite-time, hyperexponential and (as a reference) linear feedback, against measurement
  noise power, input delay and V sampling period, with the exact V solver and with Remark 1's
  recurrent bisection (Vmin = 1e-6, one STEP per update).
plant: {n: 3}
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation:
  dt: 0.001
  horizon: 10.0
  integrator: euler
  sampling: lyapunov
  precision: float64
grid:
  v_min: [1.0e-6]   # Remark 1's floor (paper solver rows only)
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]   # the paper's Figs. 6 and 7-8
  seeds: 5
  noise_power: [0, 1.0e-6, 1.0e-5, 1.0e-4]
  noise_sample_time: 0.001
  delay: [0, 0.01, 0.05]
  sampling_period: [0.001, 0.01, 0.1]
metrics:
  tail_window: 2.0
  eps: [1.0e-2, 1.0e-4, 1.0e-6]
  divergence_bound: 1.0e6
outputs:
  chunk_size: 180   # 2 chunks per combination, no padding
  traces: 3
  trace_points: 300
