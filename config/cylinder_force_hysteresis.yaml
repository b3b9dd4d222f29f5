# Written by `python -m pam_tools.calibrate.hysteresis`; do not edit by hand.
inverse_hysteresis:
  k_h: 0.06000000000000001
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
  - 0.4311629299813312
  - 0.0630945937046774
  - -0.006568894241602867
  - -0.0035583105260201396
  - 0.0006996110409009555
  weights:
  - 0.43116292998133104
  - -0.3446425420580503
  - -0.0034203672942319787
  - -0.07320823932037578
  - -0.026486678297154554
  - -0.002987300817616341
  - 0.0
  - -0.03956323369092815
identification:
  rig_file: config/cylinder_force.yaml
  plant_sha256_16: d02660e512f59437
  excitation: fuzzy-ESO paper Eq. 43
  duration_s: 40.0
  rmse_bar: 0.017047856668860127
  online_rmse_bar: 0.017047856668860106
  comparison_model_rmse_bar: 0.016340206837784796
