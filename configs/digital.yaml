# Digital implementation: the control computed on a computer every h seconds and held, by the
# explicit scheme (zoh: u_k = u(x_k)) and the two implicit discretisations (semi_implicit:
# K_h(x_k) (I - h(A + B K_h(x_k)))^-1 x_k; implicit: the gain at the implicit Euler prediction;
# consistent: HCS c_hpc, the first input toward the n-sample target of the homogeneous flow),
# hyperjax.engine.implementations. The plant is the continuous chain, integrated exactly under
# the held input (dt = 1 ms); noise is band-limited white noise held for 1 ms.
#   hyperjax sweep configs/digital.yaml --out results/digital
name: digital
description: >-
  Digital implementation: the paper's P, K at mu = 0.2 and 0.5 under finite-time,
  hyperexponential and linear feedback, implemented explicitly (zoh), semi-implicitly,
  implicitly and consistently (HCS c_hpc), sampling period h from 1 ms to 0.1 s (7 levels),
  without and with measurement noise (2 levels) and with a 5 ms input delay; exact V, exact integration of the plant under
  the held input; the chattering index, tail |u|, tail |x_i| and time to numerical zero.
plant: {n: 3}
design:
  - {preset: paper, mu: [0.2, 0.5]}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
simulation:
  dt: 0.001
  horizon: 10.0
  integrator: exact
  sampling: [zoh, semi_implicit, implicit, consistent]
grid:
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]
  seeds: 2
  noise_power: [0, 1.0e-10, 1.0e-8]
  noise_sample_time: 0.001
  delay: [0, 0.005]
  sampling_period: [0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1]
metrics:
  tail_window: 2.0
  eps: [1.0e-2, 1.0e-4, 1.0e-6]
  divergence_bound: 1.0e6
  # the chattering index (variation of u per second over the tail), tail |u|, tail |x_i|,
  # and the time to numerical zero |x| <= 1e-30
  optional: [chattering_index, tail_amplitude, tail_max_abs_u, zero_time]
  # bisect each held implementation's largest sampling period with tail max |x| <= 1e-4
  sampling_margin: true
outputs: {chunk_size: 336, traces: 2, trace_points: 500}
