# Sampling-jitter study: the V (lyapunov) or control (zoh) update instants are aperiodic,
# each interval uniform in h (1 - j, 1 + j) for period h and jitter fraction j (Corollary 2
# allows arbitrary instants), drawn from the trajectory's seed.
#   hyperjax sweep configs/jitter.yaml             # -> results/jitter/report.md
name: jitter
description: >-
  Sampling jitter: the paper's gains (mu = 0.2) under finite-time, hyperexponential and
  linear feedback, update period 10, 50 and 100 ms with jitter fraction 0 to 0.9, sampling
  only V (lyapunov) or holding the control (zoh); exact V and Remark 1's solver (Vmin = 1e-6).
plant: {n: 3}
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 10.0, integrator: euler, sampling: [lyapunov, zoh]}
grid:
  v_min: [1.0e-6]
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]
  seeds: 5
  sampling_period: [0.01, 0.05, 0.1]
  sampling_jitter: [0, 0.25, 0.5, 0.9]
metrics: {tail_window: 2.0}
outputs: {chunk_size: 120, traces: 2, trace_points: 500, context_axes: [sampling_period]}
