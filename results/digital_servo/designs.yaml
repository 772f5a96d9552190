# hyperjax designs: P, K, mu of every design this study used; floats are written as their
# shortest round-trip decimals, so they read back bit for bit. Reuse them with
# design: {stored: THIS_FILE} (certified again before use), or sweep --resume.
kind: designs
hyperjax_version: 0.1.0
config_hash: 10cf2ecde31595ea
blocks: null
designs:
- label: hyperexponential mu=0.5
  kind: hyperexponential
  name: hyperexponential maximal rate (X >= I, gain_bound=30), n=3, mu=0.5
  mu: 0.5
  nu: null
  rate: 0.955427932989867
  solver_status: CLARABEL:optimal
  P:
  - [0.6786297963473927, 0.44938217618956977, 0.09462221400173465]
  - [0.44938217618956977, 0.3256091352165428, 0.07656241558194156]
  - [0.09462221400173465, 0.07656241558194156, 0.0228953367687143]
  K: [-13.70481416602512, -11.964550522188231, -4.299472787498013]
  certificate: {P_min_eig: 0.002133438007936671, P_max_eig: 0.9999863213741277, HP_min_eig: 0.004182730086807572,
    finite_time_rate: 1.353477713500824, hyperexponential_rate: 0.955431930811881, fixed_time_min_eig: null}
