# hyperjax designs: P, K, mu of every design this study used; floats are written as their
# shortest round-trip decimals, so they read back bit for bit. Reuse them with
# design: {stored: THIS_FILE} (certified again before use), or sweep --resume.
kind: designs
hyperjax_version: 0.1.0
config_hash: b99c9e7f395716ba
blocks: null
designs:
- label: hyperexponential mu=0.5
  kind: hyperexponential
  name: hyperexponential maximal rate (X >= I, gain_bound=30), n=4, mu=0.5
  mu: 0.5
  nu: null
  rate: 0.5120443750164105
  solver_status: CLARABEL:optimal
  P:
  - [0.27410600776117167, 0.38048072091301094, 0.20548177997927908, 0.046103011829366686]
  - [0.38048072091301094, 0.549495217564358, 0.31113531047014753, 0.07410515101766682]
  - [0.20548177997927908, 0.31113531047014753, 0.1885841977636022, 0.04959216543251831]
  - [0.046103011829366686, 0.07410515101766682, 0.04959216543251831, 0.01614121363500948]
  K: [-7.611562332369767, -12.728927534842947, -9.195118491091765, -3.584575370609409]
  certificate: {P_min_eig: 0.0003698389057058966, P_max_eig: 0.9999869069728495, HP_min_eig: 0.0009772984515189723,
    finite_time_rate: 0.6946305843797064, hyperexponential_rate: 0.5120566141011691, fixed_time_min_eig: null}
