# Two-link arm with two PAMs and parallel extension springs -- dual-PAM paper (Liang et al., AIM 2019).
# A simulation-only rig in the paper. SI units: Pa (gauge), m, rad, N, s; the muscle-law
# coefficients are the paper's Eq. 31, per bar.
/**:
  ros__parameters:
    rig:
      name: dual_pam_arm
      description: "Two-link arm, two PAMs + parallel springs (simulation), dual-PAM paper"
      namespace: /pam
      outputs: [shoulder, elbow, muscle1_length, muscle2_length]   # rad, rad, m, m
      chambers: [muscle1, muscle2]
      limits:
        pressure_min_pa: 0.0
        pressure_max_pa: 600000.0
        pressure_slew_pa_per_s: 2.0e+6
        safe_pressure_pa: 0.0         # vent: the arm hangs down (theta = 0 is stable)
        output_min: [-0.2, -0.2, 0.12, 0.22]
        output_max: [1.2, 1.2, 0.21, 0.31]
      timing:
        control_rate_hz: 100.0
        integration_step_s: 0.001
        mode: lockstep
        lockstep_timeout_s: 2.0
      watchdog:
        stale_periods: 1        # safe within 2 control periods of the last good command (schema: at most 1)
        stale_action: safe
      defaults:
        controller: lqr
        scenario: raise_shoulder
        duration_s: 10.0
    plant:
      model: dual_pam_arm
      seed: 4
      sensors:
        position:
          resolution: 0.0             # joint encoders and length sensors taken ideal (simulation paper)
          noise_std: 0.0
        pressure:
          resolution: 0.0
          noise_std: 0.0
        velocity_filter_s: 0.0
      params:
        upper_mass_kg: 2.0            # m1
        lower_mass_kg: 3.0            # m2
        upper_length_m: 0.2           # L1
        lower_length_m: 0.3           # L2 (printed "L3 = 0.3" in Eq. 31)
        upper_inertia_kg_m2: 0.026667 # I1 = m1 L1^2 / 3, slender rod about the shoulder (chosen)
        lower_inertia_kg_m2: 0.0225   # I2 = m2 L2^2 / 12, slender rod about its centroid (chosen)
        muscle_offset_m: 0.05         # r: both scenario targets satisfy Eq. 2 exactly with it
        spring_upper_n_per_m: 4.0     # k1
        spring_lower_n_per_m: 5.0     # k2
        gravity_m_s2: 9.8
        joint_damping_n_m_s_per_rad: 0.0
        muscle_upper:                 # f0, f1, sp0..sp3, dp0, dp1 of Eq. 31
          f0: 0.0
          f1: 141.13
          s0: 76.79
          s1: -1.54
          s2: -0.4716
          s3: 0.0969
          d0: -0.87
          d1: 76.79
        muscle_lower:                 # f2, f3, sp4..sp7, dp2, dp3 of Eq. 31
          f0: 0.0
          f1: 150.24
          s0: 78.21
          s1: -1.6
          s2: -0.3214
          s3: 0.0821
          d0: -0.4716
          d1: 0.47
        regulator_time_constant_s: 0.03
    controllers:
      pid_shoulder:
        law: pid                      # a PI on the shoulder only
        kp_pa_per_unit: 2.0e+5
        ki_pa_per_unit_s: 2.0e+5
        kd_pa_s_per_unit: 2.0e+4
        derivative_filter_s: 0.02
        output_min_pa: 0.0
        output_max_pa: 600000.0
        chamber_bias_pa: [0.0, 60000.0]
        chamber_gain: [1.0, 0.0]
      lqr:
        law: lqr                      # dual-PAM paper Eq. 26-30: discrete design on the linearisation
        target_rad: [0.5266, 0.5255]  # (Lp1, Lp2) = (0.175, 0.275) m through Eq. 2
        q_diag: [100.0, 100.0, 1.0, 1.0]
        r_diag: [1.0, 1.0]            # per bar^2
        gains: designed
        model:                        # the law's design model (pam_control/laws/__init__.py): the arm as
                                      # identified; here the plant.params values, so K is the same
          upper_mass_kg: 2.0
          lower_mass_kg: 3.0
          upper_length_m: 0.2
          lower_length_m: 0.3
          upper_inertia_kg_m2: 0.026667
          lower_inertia_kg_m2: 0.0225
          muscle_offset_m: 0.05
          spring_upper_n_per_m: 4.0
          spring_lower_n_per_m: 5.0
          gravity_m_s2: 9.8
          joint_damping_n_m_s_per_rad: 0.0
          muscle_upper:
            f0: 0.0
            f1: 141.13
            s0: 76.79
            s1: -1.54
            s2: -0.4716
            s3: 0.0969
            d0: -0.87
            d1: 76.79
          muscle_lower:
            f0: 0.0
            f1: 150.24
            s0: 78.21
            s1: -1.6
            s2: -0.3214
            s3: 0.0821
            d0: -0.4716
            d1: 0.47
          regulator_time_constant_s: 0.03
      lqr_paper_gains:
        law: lqr                      # the published gains of Eq. 32, Eq. 29 read in bar: p [bar] = p_ff - K e_q.
        target_rad: [0.5266, 0.5255]  # Reproduces the paper at its conditions (config/dual_pam_arm_paper.yaml:
        gains: paper                  # 2 % settling 4.2-5.8 s); here it is unstable: its fast pole (-479 1/s)
        paper_reading: pressure_bar   # needs >= 200 Hz (125 Hz: unstable even with a 1 ms regulator) and no
                                      # 20 bar/s slew limit (unstable with it even at 1 kHz); the 30 ms lag alone
                                      # is not the cause (1 kHz, 30 ms, no slew limit: 2 % in 4.3-6.0 s).
        model:                        # the law's design model (pam_control/laws/__init__.py): the arm as
                                      # identified; here the plant.params values, so K is the same
          upper_mass_kg: 2.0
          lower_mass_kg: 3.0
          upper_length_m: 0.2
          lower_length_m: 0.3
          upper_inertia_kg_m2: 0.026667
          lower_inertia_kg_m2: 0.0225
          muscle_offset_m: 0.05
          spring_upper_n_per_m: 4.0
          spring_lower_n_per_m: 5.0
          gravity_m_s2: 9.8
          joint_damping_n_m_s_per_rad: 0.0
          muscle_upper:
            f0: 0.0
            f1: 141.13
            s0: 76.79
            s1: -1.54
            s2: -0.4716
            s3: 0.0969
            d0: -0.87
            d1: 76.79
          muscle_lower:
            f0: 0.0
            f1: 150.24
            s0: 78.21
            s1: -1.6
            s2: -0.3214
            s3: 0.0821
            d0: -0.4716
            d1: 0.47
          regulator_time_constant_s: 0.03
      lqr_paper_gains_force:
        law: lqr                      # Eq. 29 as printed: p = (1/lambda)(-K e_q + ...), lambda ~141-151 N/bar.
        target_rad: [0.5266, 0.5255]  # Slowest closed-loop pole -0.29 1/s: even at the paper's conditions it
        gains: paper                  # takes 11.9-15.9 s to 2 %; here it has not settled after 10 s.
        paper_reading: force
        model:                        # the law's design model (pam_control/laws/__init__.py): the arm as
                                      # identified; here the plant.params values, so K is the same
          upper_mass_kg: 2.0
          lower_mass_kg: 3.0
          upper_length_m: 0.2
          lower_length_m: 0.3
          upper_inertia_kg_m2: 0.026667
          lower_inertia_kg_m2: 0.0225
          muscle_offset_m: 0.05
          spring_upper_n_per_m: 4.0
          spring_lower_n_per_m: 5.0
          gravity_m_s2: 9.8
          joint_damping_n_m_s_per_rad: 0.0
          muscle_upper:
            f0: 0.0
            f1: 141.13
            s0: 76.79
            s1: -1.54
            s2: -0.4716
            s3: 0.0969
            d0: -0.87
            d1: 76.79
          muscle_lower:
            f0: 0.0
            f1: 150.24
            s0: 78.21
            s1: -1.6
            s2: -0.3214
            s3: 0.0821
            d0: -0.4716
            d1: 0.47
          regulator_time_constant_s: 0.03
    scenarios:
      raise_shoulder:
        kind: steps
        times_s: [0.0]
        values: [0.5266]              # the paper's shoulder target (the LQR's target is in its block)
