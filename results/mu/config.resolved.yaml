name: mu
description: 'Design axis: the paper''s P, K with mu = 0.2 and mu = 0.5, and a Theorem 5 LMI design (mu
  = 0.2, rate 0.3), under finite-time and hyperexponential control against noise power and input delay;
  exact V and Remark 1''s solver (Vmin = 1e-6). HE / FT ratios are taken within each design.'
plant:
  n: 3
  uncertainty: {}
design:
- preset: paper
  mu: [0.2, 0.5]
- name: lmi-he mu=0.2
  lmi: hyperexponential
  mu: [0.2]
  rate: 0.3
controllers: [finite_time, hyperexponential]
solvers:
- {kind: exact, method: newton, iterations: 4}
- kind: paper
  steps_per_update: [1]
  recursion: combined
simulation:
  dt: 0.001
  horizon: 6.0
  integrator: [euler]
  sampling: [lyapunov]
  precision: float64
grid:
  x0:
  - [0.5, 0.0, 0.0]
  seeds: [0, 1, 2]
  noise_power: [0.0, 1.0e-06, 1.0e-05]
  noise_sample_time: [0.001]
  delay: [0.0, 0.01, 0.05]
  sampling_period: [0.001]
  v_min: [1.0e-06]
metrics:
  tail_window: 1.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
outputs: {chunk_size: 81, traces: 2, trace_points: 300}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: 4c077e7766b08811,
  source: configs/mu.yaml}
