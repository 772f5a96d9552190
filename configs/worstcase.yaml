# Worst-case study of the paper's design (mu = 0.2): the measurement noise and the matched
# input disturbance that hurt most within a budget, margins and accuracy exponents, FT vs HE,
# exact V and Remark 1's solver (Vmin = 1e-6). Sized for a few minutes on 2 CPU cores.
#   hyperjax worstcase configs/worstcase.yaml --out results/worstcase
name: worstcase
kind: worstcase
description: >-
  Worst cases of the paper's gains (mu = 0.2) under finite-time and hyperexponential feedback
  from x0 = (0.5, 0, 0): measurement noise bounded by 1e-3 in every component (L-inf) and a
  matched input disturbance bounded by 0.1 (L-inf), both piecewise constant on 100 ms; delay,
  saturation and uncertainty margins; accuracy exponents over noise amplitude, delay and
  sampling period.
loop:
  design: {preset: paper, mu: 0.2}
  controllers: [finite_time, hyperexponential]
  solvers:
    - {kind: exact}
    - {kind: paper, steps_per_update: 1}
  v_min: 1.0e-6
  dt: 0.004
  horizon: 12.0
  tail_window: 2.0
  integrator: rk4
  x0: [0.5, 0.0, 0.0]
search:
  objective: soft_tail_max_norm
  restarts: 16
  iterations: 20
  learning_rate: 1.0
  optimizer: sgd
  seed: 0
  # a gradient evaluation counts as 3 forward rollouts (measured 1.9-3.3 on the 2-core machine;
  # fixed here so that the committed budgets follow from the config alone, not from timing)
  gradient_cost: 3
  studies:
    - name: noise
      noise: {bound: linf, level: 1.0e-3, sample_time: 0.1}
    - name: disturbance
      disturbance: {bound: linf, level: 0.1, sample_time: 0.1}
margins:
  threshold: 1.0e-2
  delay: [0.0, 0.5]
  u_max: [0.01, 100.0]
  uncertainty_scale: [0.0, 20.0]
  box: [[0, 0, 0], [0, 0, 0], [0.5, 0.5, 0.5]]
  points: 7
  rounds: 2
  restarts: 4
  iterations: 6
exponents:
  # white noise: held for one step (4 ms), under 0.2x the loop's fastest time constant at every
  # residual down to eps = 1e-8 (the regime is decided from the run and printed in the report)
  noise: [1.0e-8, 1.0e-7, 1.0e-6, 1.0e-5, 1.0e-4, 1.0e-3]
  noise_sample_time: 0.004
  delay: [0.004, 0.008, 0.012, 0.016, 0.024, 0.032, 0.048, 0.064]
  sampling_period: [0.004, 0.008, 0.012, 0.016, 0.024, 0.032, 0.048, 0.064]
  sampling_modes: [lyapunov, zoh]   # V sampled only (converges), control held (r_i / mu)
  seeds: 8
  horizon: 24.0          # longer than the search: a 12 s tail still holds the end of the transient at 1e-8
  bootstrap: 1000
  trace_every: 5
  worst_noise:           # the worst L-inf noise found at each amplitude (a search per level)
    levels: [1.0e-6, 1.0e-5, 1.0e-4, 1.0e-3]
    sample_time: 0.1
    restarts: 8
    iterations: 10
