# The design axis: the paper's gains at mu = 0.2 and 0.5 (the two degrees the paper uses) and an
# LMI hyperexponential design at mu = 0.2, all in one compiled program per controller and solver,
# under measurement noise and input delay.
#   hyperjax sweep configs/mu.yaml --out results/mu
name: mu
description: >-
  Design axis: the paper's P, K with mu = 0.2 and mu = 0.5, and a Theorem 5 LMI design
  (mu = 0.2, rate 0.3), under finite-time and hyperexponential control against noise power and
  input delay; exact V and Remark 1's solver (Vmin = 1e-6). HE / FT ratios are taken within
  each design.
plant: {n: 3}
design:
  - {preset: paper, mu: [0.2, 0.5]}
  - {name: lmi-he mu=0.2, lmi: hyperexponential, mu: 0.2, rate: 0.3}
controllers: [finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 6.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]
  x0: [[0.5, 0.0, 0.0]]
  seeds: 3
  noise_power: [0, 1.0e-6, 1.0e-5]
  noise_sample_time: 0.001
  delay: [0, 0.01, 0.05]
metrics: {tail_window: 1.0, eps: [1.0e-2, 1.0e-4, 1.0e-6], divergence_bound: 1.0e6}
outputs: {chunk_size: 81, traces: 2, trace_points: 300}
