"""Shared sweep configs for the CLI and sweep tests."""

# Tiny sweep: 0.2 s horizon, 5 static combinations, 16 or 32 trajectories each.
TINY = """\
name: tiny
design: {preset: paper, mu: 0.2}
controllers: [linear, finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: 1}
simulation: {dt: 0.001, horizon: 0.2}
grid:
  v_min: [1.0e-6, 1.0e-9]   # Remark 1's floor (paper solver rows only)
  x0: [[0.5, 0, 0], [1.0, 0, 0]]
  seeds: 2
  noise_power: [0, 1.0e-5]
  delay: [0, 0.01]
  sampling_period: [0.001, 0.01]
metrics: {tail_window: 0.05}
outputs: {chunk_size: 16, traces: 2, trace_points: 40}
"""
CSVS = ("results.csv", "summary.csv", "degradation.csv", "traces.csv")
