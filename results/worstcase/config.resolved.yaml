kind: worstcase
name: worstcase
description: 'Worst cases of the paper''s gains (mu = 0.2) under finite-time and hyperexponential
  feedback from x0 = (0.5, 0, 0): measurement noise bounded by 1e-3 in every component
  (L-inf) and a matched input disturbance bounded by 0.1 (L-inf), both piecewise constant
  on 100 ms; delay, saturation and uncertainty margins; accuracy exponents over noise
  amplitude, delay and sampling period.'
loop:
  design:
    preset: paper
    mu: [0.2]
  controllers: [finite_time, hyperexponential]
  solvers:
  - {kind: exact, method: newton, iterations: 4}
  - kind: paper
    steps_per_update: [1]
    recursion: combined
  v_min: 1.0e-06
  dt: 0.004
  horizon: 12.0
  tail_window: 2.0
  integrator: rk4
  x0: [0.5, 0.0, 0.0]
  divergence_bound: 1000000.0
search:
  objective: soft_tail_max_norm
  eps: 0.01
  restarts: 16
  iterations: 20
  learning_rate: 1.0
  optimizer: sgd
  seed: 0
  gradient_cost: 3.0
  studies:
  - name: noise
    noise: {bound: linf, level: 0.001, sample_time: 0.1}
  - name: disturbance
    disturbance: {bound: linf, level: 0.1, sample_time: 0.1}
margins:
  threshold: 0.01
  delay: [0.0, 0.5]
  u_max: [0.01, 100.0]
  uncertainty_scale: [0.0, 20.0]
  box:
  - [0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0]
  - [0.5, 0.5, 0.5]
  points: 7
  rounds: 2
  restarts: 4
  iterations: 6
exponents:
  noise: [1.0e-08, 1.0e-07, 1.0e-06, 1.0e-05, 0.0001, 0.001]
  noise_sample_time: 0.004
  delay: [0.004, 0.008, 0.012, 0.016, 0.024, 0.032, 0.048, 0.064]
  sampling_period: [0.004, 0.008, 0.012, 0.016, 0.024, 0.032, 0.048, 0.064]
  sampling_modes: [lyapunov, zoh]
  seeds: 8
  bootstrap: 1000
  trace_every: 5
  horizon: 24.0
  worst_noise:
    levels: [1.0e-06, 1.0e-05, 0.0001, 0.001]
    sample_time: 0.1
    restarts: 8
    iterations: 10
