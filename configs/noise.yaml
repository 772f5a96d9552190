# Noise study: band-limited white measurement noise (MATH.md point 7: each component is
# N(0, power / t_c), held for the sample time t_c), from none to large, at two sample times.
#   hyperjax sweep configs/noise.yaml              # -> results/noise/report.md
name: noise
description: >-
  Measurement noise: the paper's gains (mu = 0.2) under finite-time, hyperexponential and
  linear feedback, noise power from 1e-7 to 1e-3 at sample times 1 ms and 10 ms, exact V and
  Remark 1's solver (Vmin = 1e-6, one STEP per update), 10 seeds.
plant: {n: 3}
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 10.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]   # Remark 1's floor (paper solver rows only)
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]
  seeds: 10
  noise_power: [0, 1.0e-7, 1.0e-6, 1.0e-5, 1.0e-4, 1.0e-3]
  noise_sample_time: [0.001, 0.01]
metrics: {tail_window: 2.0}
outputs: {chunk_size: 512, traces: 2, trace_points: 500}
