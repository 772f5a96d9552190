# hyperjax designs: P, K, mu of every design this study used; floats are written as their
# shortest round-trip decimals, so they read back bit for bit. Reuse them with
# design: {stored: THIS_FILE} (certified again before use), or sweep --resume.
kind: designs
hyperjax_version: 0.1.0
config_hash: d7bc89d5d257c98a
blocks: null
designs:
- label: upgrade mu=0.2
  kind: upgrade
  name: upgrade of a linear K (mu in (0, 1]), mu=0.2
  mu: 0.2
  nu: null
  rate: 0.2653535403372749
  solver_status: CLARABEL:optimal
  P:
  - [11207.378371273131, 7590.42552179878, 1849.0124103054077, 148.3194559735627]
  - [7590.42552179878, 11549.66643970523, 2940.9011757973267, 238.99434636586082]
  - [1849.0124103054077, 2940.9011757973267, 1197.5464948805893, 95.03523929580234]
  - [148.3194559735627, 238.99434636586082, 95.03523929580234, 9.860266296661583]
  K: [-19.620000000000026, -44.05371831018789, -38.64795354111579, -11.2008886737719]
  certificate: {P_min_eig: 2.2968802935670554, P_max_eig: 19602.817477425815, HP_min_eig: 4.463993356267967,
    finite_time_rate: 0.2653535403372749, hyperexponential_rate: 0.09193068421415715, fixed_time_min_eig: null}
- label: upgrade mu=0.5
  kind: upgrade
  name: upgrade of a linear K (mu in (0, 1]), mu=0.5
  mu: 0.5
  nu: null
  rate: 0.2653978394716271
  solver_status: CLARABEL:optimal
  P:
  - [11207.508631858333, 7590.531478978642, 1849.0279918563222, 148.3226063994798]
  - [7590.531478978642, 11549.778419555865, 2940.9477575741976, 238.99913957181224]
  - [1849.0279918563222, 2940.9477575741976, 1197.5381768730529, 95.03859196559057]
  - [148.3226063994798, 238.99913957181224, 95.03859196559057, 9.861046487328245]
  K: [-19.620000000000026, -44.05371831018789, -38.64795354111579, -11.2008886737719]
  certificate: {P_min_eig: 2.2970956200458486, P_max_eig: 19603.052340987117, HP_min_eig: 3.915826675368919,
    finite_time_rate: 0.2653978394716271, hyperexponential_rate: 0.06253798773912314, fixed_time_min_eig: null}
