# hyperjax designs: P, K, mu of every design this study used; floats are written as their
# shortest round-trip decimals, so they read back bit for bit. Reuse them with
# design: {stored: THIS_FILE} (certified again before use), or sweep --resume.
kind: designs
hyperjax_version: 0.1.0
config_hash: 8cabeaff7a0138c4
blocks: null
designs:
- label: design
  kind: preset
  name: paper Example 1 (mu=0.2)
  mu: 0.2
  nu: null
  rate: 1.2762170522720047
  solver_status: preset
  P:
  - [3.3119, 3.2943, 0.8806]
  - [3.2943, 5.2366, 1.4426]
  - [0.8806, 1.4426, 0.9682]
  K: [-4.2618, -7.7818, -3.2635]
  certificate: {P_min_eig: 0.4999295531505877, P_max_eig: 8.103172798949732, HP_min_eig: 1.031890488127267,
    finite_time_rate: 1.2762170522720047, hyperexponential_rate: 0.44622327408042406, fixed_time_min_eig: null}
