# Single horizontal PAM on a table -- ZN paper (Sakthivelu and Chong).
# Festo MAS-20-250N, LVDT, MPPE regulator, 500 Hz. SI units: Pa (gauge), m, N, s.
/**:
  ros__parameters:
    rig:
      name: single_pam_horizontal
      description: "Horizontal Festo MAS-20-250N on a lubricated table, ZN paper"
      namespace: /pam
      outputs: [contraction]          # m, table displacement = muscle contraction
      chambers: [muscle]
      limits:
        pressure_min_pa: 0.0
        pressure_max_pa: 600000.0
        pressure_slew_pa_per_s: 3.0e+6
        safe_pressure_pa: 0.0
        output_min: [-0.005]
        output_max: [0.065]
      timing:
        control_rate_hz: 500.0        # the paper's 500 Hz sampling
        integration_step_s: 0.0005
        mode: lockstep
        lockstep_timeout_s: 2.0
      watchdog:
        stale_periods: 1        # safe within 2 control periods of the last good command (schema: at most 1)
        stale_action: safe
      defaults:
        controller: pid
        scenario: steps_10_50mm
        duration_s: 25.0
    plant:
      model: horizontal_pam
      seed: 2
      sensors:
        position:
          resolution: 1.0e-6          # m; LVDT through a 16-bit ADC (assumption)
          noise_std: 2.0e-6
        pressure:
          resolution: 100.0
          noise_std: 0.0
        velocity_filter_s: 0.01
      params:
        nominal_length_m: 0.25
        moving_mass_kg: 0.5           # "low mass": table carriage + half the muscle (chosen)
        # Fce = f1 P and K(P) = k0 + k1 P chosen so that P = 0.5 bar -> 10 mm and
        # 5.5 bar -> 55 mm (ZN paper Section III), with the MAS-20's ~250 N/bar.
        contractile_n_per_pa: 2.5e-3
        stiffness_n_per_m: 11250.0
        stiffness_n_per_m_pa: 0.025
        damping_n_s_per_m: 2000.0     # time constants about 0.15 s (chosen)
        damping_n_s_per_m_pa: 0.005
        load_force_n: 0.0
        friction_coulomb_n: 4.0       # lubricated table (chosen); static > Coulomb gives the
        friction_static_n: 15.0       # stick-slip limit cycle the paper saw at low contraction
        friction_stribeck_m_per_s: 0.001
        friction_stiffness_n_per_m: 3.0e+6   # presliding 5 um: stiff enough that the PI must slip
        friction_damping_n_s_per_m: 300.0
        friction_viscous_n_s_per_m: 20.0
        regulator_time_constant_s: 0.03
    daq:                              # plant_daq: ZN rig wiring (LVDT, MPPE)
      backend: nidaqmx
      device: Dev1
      read_timeout_s: 0.05
      stuck_periods: 0
      analog_inputs:
        contraction:                  # LVDT conditioner, +-10 V over +-50 mm around mid stroke (assumption)
          physical: ai0
          role: output
          index: 0
          units_per_volt: 0.005
          offset: 0.03
          min_v: -10.0
          max_v: 10.0
          terminal: DIFF
          plausible_min: -0.01
          plausible_max: 0.07
        muscle_pressure:
          physical: ai1
          role: pressure
          index: 0
          units_per_volt: 60000.0
          min_v: 0.0
          max_v: 10.0
          plausible_min: -20000.0
          plausible_max: 650000.0
      analog_outputs:
        muscle:
          physical: ao0
          pa_per_volt: 60000.0
          min_v: 0.0
          max_v: 10.0
    controllers:
      pid:
        law: pid
        kp_pa_per_unit: 2.0e+7           # tuned in-process; zn_pid below tunes itself on the loop
        ki_pa_per_unit_s: 1.0e+8
        kd_pa_s_per_unit: 0.0
        derivative_filter_s: 0.01
        output_min_pa: 0.0
        output_max_pa: 600000.0
      zn_pid:
        law: zn_pid                   # ZN paper: ultimate-gain test at 30 mm, then Table I
        rule: PI
        tuning: ultimate_gain
        tuning_operating_point: 0.03  # m, mid contraction (ZN paper Section IV)
        initial_gain: 2.0             # small against the Kc found (~150): the test ends inside the 60 s
        gain_step_ratio: 1.4
        kick: 0.001                   # m; cycles the regulator's slew/range limits sustain are retried with
        min_kick: 2.0e-5              # 20 um (10x the LVDT noise); this rig's cycles stay actuator-limited:
        limited_fraction: 0.02        # report limited_by: actuator (docs/papers.md, ZN). Near Kc the
                                      # 30 bar/s slew passes at most ~7 um of error cycle, below min_amplitude
                                      # (default 50 um): here a cycle can only count as the plant's with no slew
        max_gain: 300.0
        step_hold_s: 3.0
        abort_min: 0.005
        abort_max: 0.06
        settle_s: 3.0
        # static linearizer, from `python -m pam_tools.calibrate.linearizer config/single_pam_horizontal.yaml`
        linearizer_output: [0.0, 0.00967105, 0.0180972, 0.025081, 0.0309645, 0.0359896, 0.04033, 0.0441176, 0.0474513, 0.0504092, 0.0530505, 0.0554239]
        linearizer_pressure_pa: [0.0, 51818.2, 103636.4, 155454.5, 207272.7, 259090.9, 310909.1, 362727.3, 414545.5, 466363.6, 518181.8, 570000.0]
      zn_pid_relay:
        law: zn_pid                   # Astrom-Hagglund relay test: bounded amplitude, then Table I
        rule: PI
        tuning: relay
        tuning_operating_point: 0.03
        relay_amplitude: 0.002        # m
        relay_hysteresis: 0.0002
        step_hold_s: 4.0
        abort_min: 0.005
        abort_max: 0.06
        settle_s: 3.0
        linearizer_output: [0.0, 0.00967105, 0.0180972, 0.025081, 0.0309645, 0.0359896, 0.04033, 0.0441176, 0.0474513, 0.0504092, 0.0530505, 0.0554239]
        linearizer_pressure_pa: [0.0, 51818.2, 103636.4, 155454.5, 207272.7, 259090.9, 310909.1, 362727.3, 414545.5, 466363.6, 518181.8, 570000.0]
      zn_pid_paper_gains:
        law: zn_pid                   # Table I applied to the paper's Kc = 0.95, Tc = 7.532 s
        rule: PI
        tuning: none
        kc: 0.95
        tc_s: 7.532
        tuning_operating_point: 0.03  # m; only where report() converts Kc to Pa/m (linearizer slope there)
        linearizer_output: [0.0, 0.00967105, 0.0180972, 0.025081, 0.0309645, 0.0359896, 0.04033, 0.0441176, 0.0474513, 0.0504092, 0.0530505, 0.0554239]
        linearizer_pressure_pa: [0.0, 51818.2, 103636.4, 155454.5, 207272.7, 259090.9, 310909.1, 362727.3, 414545.5, 466363.6, 518181.8, 570000.0]
      zn_pid_paper:
        law: zn_pid                   # the gains the ZN paper ran: "Kp is 0.57, Ki is 1.555 and Kd is 0.01 ...
        tuning: gains                 # used as the PID gain for both PI and PID" (Section IV). Read as Kp, Ti, Td:
        kp: 0.57                      # the paper's "Ki" column of Table I is Tc / 1.2 and Tc / 2 (a time) and its
        ti_s: 1.555                   # calculated "Ki is 3.766" = Tc / 2, "Kd is 0.9415" = Tc / 8: Ti and Td in s
        td_s: 0.01
        tuning_operating_point: 0.03  # m; only where report() converts Kp to Pa/m (linearizer slope there)
        linearizer_output: [0.0, 0.00967105, 0.0180972, 0.025081, 0.0309645, 0.0359896, 0.04033, 0.0441176, 0.0474513, 0.0504092, 0.0530505, 0.0554239]
        linearizer_pressure_pa: [0.0, 51818.2, 103636.4, 155454.5, 207272.7, 259090.9, 310909.1, 362727.3, 414545.5, 466363.6, 518181.8, 570000.0]
    scenarios:
      steps_10_50mm:
        kind: steps                   # ZN paper Fig. 7: 10-50 mm in 10 mm increments
        times_s: [0.0, 5.0, 10.0, 15.0, 20.0]
        values: [0.01, 0.02, 0.03, 0.04, 0.05]
      tune_then_steps:
        kind: steps                   # 60 s at 30 mm for the tuning test, then ZN paper Fig. 7 steps
        times_s: [0.0, 60.0, 65.0, 70.0, 75.0, 80.0]
        values: [0.03, 0.01, 0.02, 0.03, 0.04, 0.05]
      sinusoid_0p1hz:
        kind: sinusoid                # Fig. 9: 0.1 Hz at 30 mm
        low: 0.0
        high: 0.03
        frequency_hz: 0.1
      sinusoid_0p05hz:
        kind: sinusoid                # Fig. 10: 0.05 Hz at 40 mm
        low: 0.0
        high: 0.04
        frequency_hz: 0.05
      triangle:
        kind: triangle                # Fig. 8
        low: 0.01
        high: 0.05
        period_s: 20.0
