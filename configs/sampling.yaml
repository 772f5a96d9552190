# Sampling study: the V update period, with only V sampled (u(V_i, x(t)), Proposition 1 /
# Corollary 2: "lyapunov") or with the control computed at the sample and held ("zoh").
#   hyperjax sweep configs/sampling.yaml           # -> results/sampling/report.md
name: sampling
description: >-
  Sampling: the paper's gains (mu = 0.2) under finite-time, hyperexponential and linear
  feedback, V (or control) sampling period from 1 ms to 0.5 s in both modes (only V sampled;
  control held), five initial states, no noise; exact V and Remark 1's solver (Vmin = 1e-6,
  one STEP per update).
plant: {n: 3}
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 10.0, integrator: euler, sampling: [lyapunov, zoh]}
grid:
  v_min: [1.0e-6]   # Remark 1's floor (paper solver rows only)
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.5, 0.5, 0.0]]
  seeds: 1
  sampling_period: [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5]
metrics: {tail_window: 2.0}
outputs: {chunk_size: 512, traces: 2, trace_points: 500}
