# Written by `python -m pam_tools.identify_hysteresis`; do not edit by hand.
inverse_hysteresis:
  k_h: 0.0125
  thresholds:
  - 0.0
  - 0.125
  - 0.25
  - 0.375
  - 0.5
  - 0.625
  - 0.75
  - 0.875
  poly:
  - 1.8972977114013667
  - -5.761294290516706
  - 19.53489981846525
  - -27.468769776145763
  - 13.668348182504955
  weights:
  - 1.8972977114013336
  - -0.884597133862792
  - 0.0
  - 0.0
  - 0.0
  - -0.059272264901999654
  - -0.1246452548236322
  - -32.856362222817744
identification:
  rig_file: config/cylinder_force.yaml
  rig_sha256_16: 75efeea54cb25b0a
  excitation: fuzzy-ESO paper Eq. 43
  duration_s: 40.0
  rmse_bar: 0.020221345941153112
  online_rmse_bar: 0.02022134594115306
  comparison_model_rmse_bar: 0.020396836970780048
