# Robustness of each rig's paper law (simulation): plant physical parameters -20 % / +20 % one at a
# time and all together (seeded Monte-Carlo), sensor noise x3, +10 ms extra sensor delay.
#   .venv/bin/pam-campaign run config/campaigns/robustness.yaml --out runs/robustness
# Its table per case is in runs/robustness/summary.md ("Per case").
campaign:
  name: robustness
  description: >-
    Each rig's paper law under plant parameter spread (+-20 %, one at a time and all together),
    sensor noise x3 and +10 ms sensor delay. Simulation only.
  seed: 2026
  rigs:
    single_pam: {file: ../single_pam.yaml, controllers: [cftoc], scenarios: [steps], duration_s: 30.0}
    single_pam_horizontal:
      file: ../single_pam_horizontal.yaml
      controllers: [zn_pid]       # the ZN paper's method: ultimate-gain test, then Table I PI
      scenarios: [tune_then_steps]
      duration_s: 85.0
    ankle: {file: ../ankle.yaml, controllers: [computed_torque_pid], scenarios: [sinusoid_0p5hz], duration_s: 10.0}
    dual_pam_arm: {file: ../dual_pam_arm.yaml, controllers: [lqr], scenarios: [raise_shoulder], duration_s: 10.0}
    cylinder_force:
      file: ../cylinder_force.yaml
      controllers: [fuzzy_eso_blf]
      scenarios: [experiment_1]
      duration_s: 30.0
  cases:
    nominal:
      description: the rig file as it is
    params_one_at_a_time:
      description: every physical plant parameter -20 % and +20 %, one at a time
      perturb:
        plant.params.**:
          mode: relative
          values: [-0.2, 0.2]
          one_at_a_time: true
          # not physical parameters of the plant: table grids, gravity, the scenario's input
          # disturbance, a friction smoothing velocity
          exclude: ["*table*", "gravity*", "disturbance*", "joint_coulomb_velocity*"]
    params_all_together:
      description: every physical plant parameter drawn uniformly in +-20 %, independently (10 seeded draws)
      samples: 10
      perturb:
        plant.params.**:
          mode: relative
          distribution: uniform
          low: -0.2
          high: 0.2
          exclude: ["*table*", "gravity*", "disturbance*", "joint_coulomb_velocity*"]
    noise_x3:
      description: every sensor noise standard deviation x3 (rigs without sensor noise stay noise-free)
      perturb:
        plant.sensors.**.noise_std: {mode: scale, values: [3.0]}
    delay_10ms:
      description: +10 ms on the output sensor, in whole control periods rounded up (ankle, 50 Hz - 20 ms)
      perturb:
        plant.sensors.position.delay_periods: {mode: absolute, unit: s, values: [0.01], base: 0}
