# Output feedback on the DC-motor servo (configs/servo.yaml's plant) measured through its angle
# y = x1: FT / HE / linear control of one LMIHypC design in canonical coordinates fed the state
# or an observer's estimate, against the output noise, an input delay and the sampling period.
#   hyperjax sweep configs/output_feedback_servo.yaml --out results/output_feedback_servo
name: output_feedback_servo
description: >-
  DC-motor position servo observed from its angle (y = x1): finite-time, hyperexponential and
  linear control of one LMIHypC design (mu = 0.5, |K| <= 30; zoh) fed the state or the
  estimate of a Luenberger, a homogeneous finite-time (nu = -0.2, explicit and implicit) or a
  nearly fixed-time (nu = -0.2 / 0.2) observer on the motor's model, all designed at rate 3 by
  the dual LMI, under output noise (t_c = 1 ms), an input delay and two sampling periods.
plant:
  A: [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]]
  B: [[0], [0], [2]]
  C: [[1, 0, 0]]
design: {lmi: hyperexponential, mu: 0.5, gain_bound: 30}
controllers: [linear, finite_time, hyperexponential]
observers:
  - {kind: state}
  - {kind: luenberger, rate: 3, update: exact}
  - {kind: homogeneous, nu: -0.2, rate: 3, update: explicit}
  - {kind: homogeneous, nu: -0.2, rate: 3, update: implicit}
  - {kind: fixed_time, nu: -0.2, nu_far: 0.2, rate: 3, update: implicit}
simulation: {dt: 0.001, horizon: 5.0, integrator: exact, sampling: zoh}
grid:
  x0: [[1.0, 0.0, 0.0]]
  seeds: 3
  noise_power: [0, 1.0e-14, 1.0e-12, 1.0e-10, 1.0e-8]
  noise_sample_time: 0.001
  delay: [0, 0.01]
  sampling_period: [0.001, 0.01]
metrics: {tail_window: 1.0}
outputs: {chunk_size: 60, traces: 2, trace_points: 250}
