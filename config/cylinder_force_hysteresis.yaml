# Written by `python -m pam_tools.identify_hysteresis`; do not edit by hand.
inverse_hysteresis:
  k_h: 0.015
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
  - 1.9670919706615604
  - -6.991146946147173
  - 23.653687253164897
  - -33.102183059001426
  - 16.3719144630943
  weights:
  - 1.96709197066136
  - -0.8783661337589033
  - -0.08599591962223825
  - 0.0
  - 0.0
  - 0.0
  - -0.28494158841909184
  - -32.5421284492339
identification:
  rig_file: config/cylinder_force.yaml
  rig_sha256_16: be715a6397a8245e
  excitation: fuzzy-ESO paper Eq. 43
  duration_s: 40.0
  rmse_bar: 0.022377468829540642
  online_rmse_bar: 0.02237746882954066
