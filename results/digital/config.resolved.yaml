name: digital
description: 'Digital implementation: the paper''s P, K at mu = 0.2 and 0.5 under finite-time, hyperexponential
  and linear feedback, implemented explicitly (zoh), semi-implicitly, implicitly and consistently (HCS
  c_hpc), sampling period h from 1 ms to 0.1 s (7 levels), without and with measurement noise (2 levels)
  and with a 5 ms input delay; exact V, exact integration of the plant under the held input; the chattering
  index, tail |u|, tail |x_i| and time to numerical zero.'
plant:
  n: 3
  uncertainty: {}
design:
- preset: paper
  mu: [0.2, 0.5]
controllers: [linear, finite_time, hyperexponential]
solvers:
- {kind: exact, method: newton, iterations: 4}
simulation:
  dt: 0.001
  horizon: 10.0
  integrator: [exact]
  sampling: [zoh, semi_implicit, implicit, consistent]
  precision: float64
grid:
  x0:
  - [1.0, 0.0, 0.0]
  - [0.5, 0.0, 0.0]
  seeds: [0, 1]
  noise_power: [0.0, 1.0e-10, 1.0e-08]
  noise_sample_time: [0.001]
  delay: [0.0, 0.005]
  sampling_period: [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1]
  v_min: [1.0e-06]
metrics:
  tail_window: 2.0
  eps: [0.01, 0.0001, 1.0e-06]
  divergence_bound: 1000000.0
  optional: [chattering_index, tail_amplitude, tail_max_abs_u, zero_time]
  sampling_margin: true
outputs: {chunk_size: 336, traces: 2, trace_points: 500}
provenance: {hyperjax_version: 0.1.0, jax_version: 0.10.2, device: 'cpu: cpu', x64: true, config_hash: 87ab5547de4dfa99,
  source: configs/digital.yaml}
