# Disturbance study (the paper's open question "robustness with respect to disturbances"):
# a matched input disturbance d(t) added to the applied control (constant, sinusoid, band-
# limited noise) and a state disturbance w(t) along x2' (sinusoid).
#   hyperjax sweep configs/disturbance.yaml        # -> results/disturbance/report.md
name: disturbance
description: >-
  Disturbances: the paper's gains (mu = 0.2) under finite-time, hyperexponential and linear
  feedback, with a matched input disturbance (constant 0 to 1, a 1 Hz sinusoid of amplitude 0
  to 1, band-limited noise of power 0 to 1e-3 with sample time 10 ms) and a 1 Hz state
  disturbance along x2 of amplitude 0 to 0.3; exact V and Remark 1's solver (Vmin = 1e-6).
plant: {n: 3}
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: [1]}
simulation: {dt: 0.001, horizon: 10.0, integrator: euler, sampling: lyapunov}
grid:
  v_min: [1.0e-6]
  x0: [[1.0, 0.0, 0.0], [0.5, 0.0, 0.0]]
  seeds: 3
  input_disturbance: [0, 0.1, 0.3, 1.0]
  input_disturbance_amplitude: [0, 0.3, 1.0]
  input_disturbance_frequency: [1.0]
  input_disturbance_noise_power: [0, 1.0e-4, 1.0e-3]
  input_disturbance_noise_sample_time: [0.01]
  state_disturbance_amplitude: [0, 0.1, 0.3]
  state_disturbance_direction: [[0.0, 1.0, 0.0]]
  state_disturbance_frequency: [1.0]
metrics: {tail_window: 2.0}
outputs: {chunk_size: 648, traces: 3, trace_points: 500}
