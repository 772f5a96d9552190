# Output feedback on the chain of 3 integrators measured through y = x1: FT / HE / linear control
# (the paper's P, K, mu = 0.5) fed the state (noise on every state) or the estimate of a linear
# (Luenberger), homogeneous finite-time (explicit and implicit update), nearly fixed-time or
# (experimental) hyperexponential observer, against the output noise, an input delay and the
# controller's sampling period.
#   hyperjax sweep configs/output_feedback.yaml --out results/output_feedback
name: output_feedback
description: >-
  Chain of 3 integrators observed from y = x1: finite-time, hyperexponential and linear
  control (the paper's P, K, mu = 0.5; explicit digital controller, zoh) fed the state or an
  observer's estimate (Luenberger, homogeneous finite-time nu = -0.2 with explicit and implicit
  updates, nearly fixed-time nu = -0.2 / 0.2, and the experimental hyperexponential one, the
  dual of Theorem 5: nu = -0.2 inside |e| < 1, linear beyond), all observers designed at rate 3
  by the dual LMI, under output noise (t_c = 1 ms), an input delay and two sampling periods.
plant: {n: 3, C: [[1, 0, 0]]}
design: {preset: paper, mu: 0.5}
controllers: [linear, finite_time, hyperexponential]
observers:
  - {kind: state}
  - {kind: luenberger, rate: 3, update: exact}
  - {kind: homogeneous, nu: -0.2, rate: 3, update: explicit}
  - {kind: homogeneous, nu: -0.2, rate: 3, update: implicit}
  - {kind: fixed_time, nu: -0.2, nu_far: 0.2, rate: 3, update: implicit}
  - {kind: hyperexponential, nu: -0.2, rate: 3, update: implicit}
simulation: {dt: 0.001, horizon: 10.0, integrator: exact, sampling: zoh}
grid:
  x0: [[1.0, 0.0, 0.0]]
  seeds: 3
  noise_power: [0, 1.0e-14, 1.0e-12, 1.0e-10, 1.0e-8]
  noise_sample_time: 0.001
  delay: [0, 0.01]
  sampling_period: [0.001, 0.01]
metrics: {tail_window: 2.0}
outputs: {chunk_size: 60, traces: 2, trace_points: 250}
