# Delay study: a pure input delay tau in the control channel (zero input until tau has
# elapsed), with and without a little measurement noise.
#   hyperjax sweep configs/delay.yaml              # -> results/delay/report.md
name: delay
description: >-
  Input delay: the paper's gains (mu = 0.2) under finite-time, hyperexponential and linear
  feedback, delay from 0 to 0.2 s (the paper's Fig. 8 uses 0.05 s), five initial states,
  without noise and with noise power 1e-5; exact V and Remark 1's solver (Vmin = 1e-6, one
  STEP per update).
plant: {n: 3}
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 10.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]   # Remark 1's floor (paper solver rows only)
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.5, 0.5, 0.0]]
  seeds: 3
  noise_power: [0, 1.0e-5]
  delay: [0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2]
metrics: {tail_window: 2.0}
outputs: {chunk_size: 512, traces: 2, trace_points: 500}
