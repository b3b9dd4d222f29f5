# Gain search (simulation): the single PAM's PI on its step scenario, nominal and with the load
# mass -20 % / +20 %, minimising the worst RMSE of the three plus a penalty per violation.
#   .venv/bin/pam-campaign tune config/campaigns/tune_single_pam_pi.yaml --out runs/tune_pi
# DIR/best_controller.yaml is a `controllers:` block (pid_tuned) to paste into single_pam.yaml.
campaign:
  name: tune_single_pam_pi
  description: PI gains of the single PAM, robust to +-20 % load mass (simulation)
  rigs:
    single_pam: {file: ../single_pam.yaml, controllers: [pid], scenarios: [steps], duration_s: 30.0}
  cases:
    nominal: {}
    mass:
      perturb:
        plant.params.mass_kg: {mode: relative, values: [-0.2, 0.2]}
  tune:
    rig: single_pam
    controller: pid
    trials: 30
    seed: 1
    gains:
      kp_pa_per_unit: {low: 5.0e+6, high: 2.0e+8, log: true}
      ki_pa_per_unit_s: {low: 1.0e+7, high: 1.0e+9, log: true}
    objective: {metric: rmse, statistic: max, violation_penalty: 0.001, failure_penalty: 1.0}
