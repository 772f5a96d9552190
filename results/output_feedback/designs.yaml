# hyperjax designs: P, K, mu of every design this study used; floats are written as their
# shortest round-trip decimals, so they read back bit for bit. Reuse them with
# design: {stored: THIS_FILE} (certified again before use), or sweep --resume.
kind: designs
hyperjax_version: 0.1.0
config_hash: b9784a13750baf81
blocks: null
designs:
- label: paper mu=0.5
  kind: preset
  name: paper Example 1 (mu=0.5)
  mu: 0.5
  nu: null
  rate: 1.2762170522720047
  solver_status: preset
  P:
  - [3.3119, 3.2943, 0.8806]
  - [3.2943, 5.2366, 1.4426]
  - [0.8806, 1.4426, 0.9682]
  K: [-4.2618, -7.7818, -3.2635]
  certificate: {P_min_eig: 0.4999295531505877, P_max_eig: 8.103172798949732, HP_min_eig: 1.0381104787677142,
    finite_time_rate: 1.2762170522720047, hyperexponential_rate: 0.3063145839725437, fixed_time_min_eig: null}
