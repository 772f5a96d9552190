# Tune the paper's HE design (mu = 0.2) for the delay-and-noise scenario of Figs. 7-8:
# measurement noise of power 1e-5 (sample time 1 ms) and a 50 ms delay in the control channel.
# Run: hyperjax tune configs/tune_delay_noise.yaml --out results/tune_delay_noise
name: tune_delay_noise
controller: hyperexponential
design: {preset: paper, mu: 0.2}
parameters: [gain_scale, mu]
scenarios:
  x0: [[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]]
  seeds: [0, 1, 2]
  noise_power: [1.0e-5]
  noise_sample_time: 0.001
  delay: [0.05]
  dt: 0.001
  horizon: 5.0
  tail_window: 2.0
  integrator: exact
objective:
  metric: tail_rms_norm
  reduce: log_mean
optimizer:
  iterations: 20
  step: 0.1
  backtracks: 6
