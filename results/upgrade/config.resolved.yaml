name: upgrade
description: A user's LQR gain on the linearised upright cart-pole (Q = diag(1, 1, 10, 1), R = 1), kept
  as the linear controller and upgraded to finite-time and hyperexponential ILF control at mu = 0.2 and
  0.5 (certified P for A + BK with HP + PH > 0, level set touching |x| = 0.05), from a pole tilted by
  0.1 rad and a cart offset by 0.5 m, against measurement noise and input delay; exact V and Remark 1's
  solver (Vmin = 1e-6).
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
  uncertainty: {}
design:
- upgrade:
    K:
    - [1.0, 2.2453475183581975, 30.614976770557895, 6.7231180960650505]
    radius: 0.05
  mu: [0.2, 0.5]
controllers: [linear, finite_time, hyperexponential]
solvers:
- {kind: exact, method: newton, iterations: 4}
- kind: paper
  steps_per_update: [1]
  recursion: combined
simulation:
  dt: 0.001
  horizon: 10.0
  integrator: [euler]
  sampling: [lyapunov]
  precision: float64
grid:
  x0:
  - [0.0, 0.0, 0.1, 0.0]
  - [0.5, 0.0, 0.0, 0.0]
  seeds: [0, 1, 2]
  noise_power: [0.0, 1.0e-06]
  noise_sample_time: [0.001]
  delay: [0.0, 0.02]
  sampling_period: [0.001]
  v_min: [1.0e-06]
metrics:
  tail_window: 1.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 48, traces: 2, trace_points: 400}
provenance:
  hyperjax_version: 0.1.0
  jax_version: 0.10.2
  device: 'cpu: cpu'
  x64: true
  config_hash: d7bc89d5d257c98a
  source: configs/upgrade.yaml
  canonical_form:
    indices: [4]
    input_order: [1]
    cond_T: 9.83575
