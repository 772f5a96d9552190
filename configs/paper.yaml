# The paper's experiments (Figs. 1-8). The paper does not state the integration step, the noise
# sample time, how V was computed in real time or the initial state of Figs. 2-5: each is a
# key below, and REPORT.md restates them. Run: hyperjax figures configs/paper.yaml --out results/paper
name: paper
solvers:
  - {kind: exact}
  - {kind: paper, v_min: 1.0e-6, steps_per_update: 1}   # Remark 1, one STEP per control step
  - {kind: paper, v_min: 1.0e-12, steps_per_update: 1}  # the same with a lower floor
fig1_horizon: 2.0
example1:          # Figs. 2-3: FT control, V sampled with period 1, x continuous
  mu: 0.5
  x0: [1.0, 0.0, 0.0]
  dt: 0.01
  horizon: 12.0
  sampling_period: 1.0
  tail_window: 1.0
example2:          # Figs. 4-5: HE control; 14 s runs past the collapse of HE and FT (~10.7 s)
  mu: 0.2
  x0: [1.0, 0.0, 0.0]
  dt: 0.001
  horizon: 14.0
fig6:
  mu: 0.2
  x0: [1.0, 0.0, 0.0]
  dt: 0.001
  horizon: 10.0
fig7:
  mu: 0.2
  x0: [0.5, 0.0, 0.0]
  dt: 0.001
  horizon: 10.0
  noise_power: 1.0e-5
  noise_sample_time: 0.001
  seeds: [0, 1, 2, 3, 4]
fig8:
  mu: 0.2
  x0: [0.5, 0.0, 0.0]
  dt: 0.001
  horizon: 10.0
  delay: 0.05
claims:            # x0 outside x'Px < 1, where HE (linear there) and FT differ even with exact V;
  inside_x0: [0.5, 0.0, 0.0]  # every level again from inside, where they coincide with exact V
  base:
    mu: 0.2
    x0: [1.0, 0.0, 0.0]
    dt: 0.001
    horizon: 15.0
    tail_window: 3.0
    noise_sample_time: 0.001
    seeds: [0, 1, 2, 3, 4]
  noise_power: [1.0e-7, 1.0e-6, 1.0e-5, 1.0e-4]
  delay: [0.01, 0.02, 0.05, 0.1]
  sampling_period: [0.01, 0.05, 0.1, 0.5]
