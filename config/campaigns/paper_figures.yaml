# The papers' scenarios on the simulated rigs, one row per law and scenario (simulation).
#   .venv/bin/pam-campaign run config/campaigns/paper_figures.yaml --out runs/paper_figures
# Whole-run metrics here; bench/paper_figures.py prints each paper's own figures (windows, units).
campaign:
  name: paper_figures
  description: >-
    Every paper scenario with the paper's law and its comparison laws, on the simulated rigs.
    Simulation; the papers' figures are hardware (dual-PAM: simulation).
  rigs:
    cftoc_steps:       # CFTOC paper Fig. 8-10: steps and the deflation step
      file: ../single_pam.yaml
      controllers: [cftoc, cftoc_e11, pid]
      scenarios: [step_0p06, step_0p08, step_0p086]
      duration_s: 10.0
    cftoc_deflation:
      file: ../single_pam.yaml
      controllers: [cftoc, cftoc_e11, pid]
      scenarios: [deflation_0p085_0p075]
      duration_s: 20.0
    cftoc_tracking:    # CFTOC paper Fig. 11-12: pulse and sinusoid
      file: ../single_pam.yaml
      controllers: [cftoc, cftoc_e11, pid]
      scenarios: [pulse, sinusoid]
      duration_s: 20.0
    corant_sinusoids:  # CoRAnT paper Fig. 5-6 (and the PID-only ablation)
      file: ../ankle.yaml
      controllers: [computed_torque_pid, computed_torque_pid_no_compensation, pid]
      scenarios: [sinusoid_0p5hz, sinusoid_1hz]
      duration_s: 10.0
    corant_steps:
      file: ../ankle.yaml
      controllers: [computed_torque_pid, computed_torque_pid_no_compensation, pid]
      scenarios: [step_plus15, step_minus15]
      duration_s: 3.0
    dual_pam:          # dual-PAM paper Fig. 4-7 (a simulation paper)
      file: ../dual_pam_arm.yaml
      controllers: [lqr, lqr_paper_gains]
      scenarios: [raise_shoulder]
      duration_s: 10.0
    zn:                # ZN paper: ultimate-gain / relay tuning, then steps
      file: ../single_pam_horizontal.yaml
      controllers: [zn_pid, zn_pid_relay, zn_pid_paper_gains, zn_pid_paper, pid]
      scenarios: [tune_then_steps]
      duration_s: 85.0
    fuzzy_eso_exp1:    # fuzzy-ESO paper experiment 1 (no disturbance)
      file: ../cylinder_force.yaml
      controllers: [fuzzy_eso_blf, pressure_pid]
      scenarios: [experiment_1]
      duration_s: 30.0
    fuzzy_eso_exp2:    # experiment 2: input disturbance amplitude 0.3 (case below)
      file: ../cylinder_force.yaml
      controllers: [fuzzy_eso_blf_exp2, pressure_pid]
      scenarios: [experiment_2]
      duration_s: 30.0
  cases:
    paper:
      description: the rig as in its paper (experiment 1 without disturbance)
      rigs: [cftoc_steps, cftoc_deflation, cftoc_tracking, corant_sinusoids, corant_steps, dual_pam, zn,
             fuzzy_eso_exp1]
    paper_disturbed:
      description: fuzzy-ESO experiment 2, input disturbance amplitude 0.3
      rigs: [fuzzy_eso_exp2]
      perturb:
        plant.params.disturbance_amplitude: {mode: set, values: [0.3]}
