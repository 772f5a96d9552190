name: cartpole
description: Cart-pole linearised upright (open-loop poles 0, 0, +-4.65) under finite-time, hyperexponential
  and linear feedback of one LMIHypC design (Theorem 5, mu = 0.5, |K| <= 30) in canonical coordinates,
  from a pole tilted by 0.1 rad, against measurement noise, input delay and a +-20 % box on the gravity
  terms; exact V and Remark 1's solver (Vmin = 1e-6).
plant:
  n: 4
  A:
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, -0.981, 0.0]
  - [0.0, 0.0, 0.0, 1.0]
  - [0.0, 0.0, 21.582, 0.0]
  B:
  - [0.0]
  - [1.0]
  - [0.0]
  - [-2.0]
  C:
  - [1.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.0]
  uncertainty:
    box:
    - [0.0, 0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.2, 0.0]
    - [0.0, 0.0, 0.0, 0.0]
    - [0.0, 0.0, 4.3, 0.0]
design:
- lmi: hyperexponential
  mu: [0.5]
  gain_bound: 30.0
controllers: [linear, finite_time, hyperexponential]
solvers:
- {kind: exact, method: newton, iterations: 4}
- kind: paper
  steps_per_update: [1]
  recursion: combined
simulation:
  dt: 0.001
  horizon: 5.0
  integrator: [euler]
  sampling: [lyapunov]
  precision: float64
grid:
  x0:
  - [0.0, 0.0, 0.1, 0.0]
  seeds: [0, 1, 2]
  noise_power: [0.0, 1.0e-08, 1.0e-06]
  noise_sample_time: [0.001]
  delay: [0.0, 0.005, 0.02]
  sampling_period: [0.001]
  v_min: [1.0e-06]
  uncertainty_scale: [0.0, 1.0]
metrics:
  tail_window: 1.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 54, traces: 2, trace_points: 250}
provenance:
  hyperjax_version: 0.1.0
  jax_version: 0.10.2
  device: 'cpu: cpu'
  x64: true
  config_hash: b99c9e7f395716ba
  source: configs/cartpole.yaml
  canonical_form:
    indices: [4]
    input_order: [1]
    cond_T: 9.83575
