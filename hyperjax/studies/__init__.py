"""Studies a user runs from YAML: the config schema, the plan of programs, the chunked sweep
and its executors, statistics, reports, the paper's figures, tuning, the worst-case study and
the benchmark harness."""
