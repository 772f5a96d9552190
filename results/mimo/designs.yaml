# hyperjax designs: P, K, mu of every design this study used; floats are written as their
# shortest round-trip decimals, so they read back bit for bit. Reuse them with
# design: {stored: THIS_FILE} (certified again before use), or sweep --resume.
kind: designs
hyperjax_version: 0.1.0
config_hash: 08dcb7fc9ccb371b
blocks: [3, 1]
designs:
- label: hyperexponential mu=0.5
  kind: hyperexponential
  name: hyperexponential maximal rate (X >= I, gain_bound=30), blocks=(3, 1), mu=0.5
  mu: 0.5
  nu: null
  rate: 0.955427932989867
  solver_status: CLARABEL:optimal
  P:
  - [0.678717491980524, 0.449329379205785, 0.09477336505563938, -1.7575005215231164e-17]
  - [0.449329379205785, 0.32547268055010087, 0.07660896249569178, 1.2117148337915067e-17]
  - [0.09477336505563938, 0.07660896249569178, 0.022909256906312205, 2.738232175247781e-19]
  - [-1.7575005215231164e-17, 1.2117148337915067e-17, 2.738232175247781e-19, 0.009692747435469414]
  K:
  - [-13.684755954661535, -11.954062979884982, -4.299479068710808, 2.5413319692490646e-16]
  - [3.678648393100411e-15, -2.0050457213536215e-15, -2.052310632885858e-15, -1.5174846287420183]
  certificate: {P_min_eig: 0.0021386484689798805, P_max_eig: 0.9999911536628482, HP_min_eig: 0.0041956384368516935,
    finite_time_rate: 1.3517941164944314, hyperexponential_rate: 0.9554315478492151, fixed_time_min_eig: null}
