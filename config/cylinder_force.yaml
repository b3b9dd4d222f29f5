# Double-acting cylinder pressing a compliant grinding tool -- fuzzy-ESO paper (Liu et al., Actuators 2024).
# Pressure valve (second order), force sensor for validation only, 1 kHz. SI units inside:
# Pa (gauge), m, N, s; the valve coefficients a, b, c are the paper's, in bar.
/**:
  ros__parameters:
    rig:
      name: cylinder_force
      description: "Double-acting cylinder pressing a compliant tool (force control), fuzzy-ESO paper"
      namespace: /pam
      outputs: [contact_force, piston]   # N (validation sensor), m; state.position holds each value
      chambers: [cylinder]
      limits:
        pressure_min_pa: 0.0
        pressure_max_pa: 400000.0        # 4 bar: the Eq. 43 excitation needs about 2.2 bar
        pressure_slew_pa_per_s: 1.0e+7   # the valve's own dynamics are the rate limit
        safe_pressure_pa: 0.0
        output_min: [-1.0, -0.01]
        output_max: [120.0, 0.01]
      timing:
        control_rate_hz: 1000.0          # 1 ms sampling, as the paper
        integration_step_s: 0.0005
        mode: lockstep
        lockstep_timeout_s: 2.0
      watchdog:
        stale_periods: 1        # safe within 2 control periods of the last good command (schema: at most 1)
        stale_action: safe
      defaults:
        controller: fuzzy_eso_blf
        scenario: experiment_1
        duration_s: 30.0
    plant:
      model: cylinder_force
      seed: 5
      sensors:
        position:
          resolution: 0.0
          noise_std: 0.05                # N: the force sensor (validation only)
        channels:
          piston:                        # displacement sensor of the piston
            resolution: 1.0e-6
            noise_std: 1.0e-6
        pressure:
          resolution: 100.0              # Pa
          noise_std: 50.0
        velocity_filter_s: 0.0
      params:
        valve_a: 701.8                   # Eq. 1 (identified by the paper)
        valve_b: 108.6
        valve_c: 730.3
        valve_offset_bar_s2: 0.0
        piston_area_m2: 3.5e-4           # not in the paper: about 65 N of contact force at 2.1 bar (Eq. 43 peak)
        moving_mass_kg: 0.8              # M1 + M2, not in the paper (chosen)
        axis_angle_rad: 1.5707963267948966  # pi/2: "theta is fixed to pi/2" in the experiments (Section 5)
        contact_stiffness_n_per_m: 2.0e+4   # compliant tool + surface, 20 N/mm (chosen)
        contact_damping_n_s_per_m: 50.0
        seal_friction_n: 1.0             # seal friction, grows with pressure, weaker retracting:
        seal_friction_n_per_pa: 1.5e-5   # 1.5 N per bar  -> the asymmetric p-F hysteresis (chosen)
        retraction_friction_ratio: 0.6
        presliding_m: 2.0e-4
        end_stop_m: -0.002
        end_stop_stiffness_n_per_m: 1.0e+6
        disturbance_amplitude: 0.0       # Experiment 2: 0.3 (valve units) ...
        disturbance_frequency_hz: 5.0    # ... sin(10 pi t) ...
        disturbance_start_s: 15.0        # ... from 15 s
    daq:                              # plant_daq: fuzzy-ESO rig wiring; the load cell is recorded only
      backend: nidaqmx
      device: Dev1
      read_timeout_s: 0.05
      stuck_periods: 0
      analog_inputs:
        contact_force:                # force sensor, 0-10 V over 0-100 N (assumption); validation only
          physical: ai0
          role: output
          index: 0
          units_per_volt: 10.0
          min_v: -1.0
          max_v: 10.0
          terminal: DIFF
          plausible_min: -5.0
          plausible_max: 120.0
        piston:                       # displacement, +-10 V over +-10 mm (assumption)
          physical: ai1
          role: output
          index: 1
          units_per_volt: 0.001
          min_v: -10.0
          max_v: 10.0
          plausible_min: -0.01
          plausible_max: 0.01
        cylinder_pressure:            # transducer, 0-10 V = 0-10 bar (assumption)
          physical: ai2
          role: pressure
          index: 0
          units_per_volt: 100000.0
          min_v: 0.0
          max_v: 10.0
          plausible_min: -20000.0
          plausible_max: 450000.0
      analog_outputs:
        cylinder:                     # proportional pressure valve, 0-10 V = 0-6 bar (assumption)
          physical: ao0
          pa_per_volt: 60000.0
          min_v: 0.0
          max_v: 6.67                 # 4 bar, the rig's pressure_max_pa
    controllers:
      pid:
        law: pid                         # a PI on the measured contact force
        kp_pa_per_unit: 2000.0           # Pa per N; tuned in-process
        ki_pa_per_unit_s: 20000.0
        feedforward_pa: 0.0
        output_min_pa: 0.0
        output_max_pa: 400000.0
      fuzzy_eso_blf:
        law: fuzzy_eso_blf            # fuzzy-ESO paper, Experiment 1 gains
        k1: 7.0
        k2: 10.0
        mb1: 2.5
        mb2: 4.0
        zeta11: 0.1
        zeta12: 0.1
        zeta21: 0.1
        zeta22: 1.0
        lambda0: 90.0
        sigma_theta: 1.0
        varsigma_theta: 2.0
        planner:
          valve_a: 701.8
          valve_b: 108.6
          valve_c: 730.3
          moving_mass_kg: 0.8
          acceleration_filter_s: 0.01
          rate_filter_s: 0.05         # s; 0.005 lets the contact transient push z2 past mb2 (measured)
          inverse_hysteresis:         # from `python -m pam_tools.calibrate.hysteresis` (config/cylinder_force_hysteresis.yaml)
            k_h: 0.06000000000000001
            thresholds: [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875]
            poly: [0.4311629299813312, 0.0630945937046774, -0.006568894241602867, -0.0035583105260201396, 0.0006996110409009555]
            weights: [0.43116292998133104, -0.3446425420580503, -0.0034203672942319787, -0.07320823932037578, -0.026486678297154554, -0.002987300817616341, 0.0, -0.03956323369092815]
      fuzzy_eso_blf_exp2:
        law: fuzzy_eso_blf            # Experiment 2: k1 = 5, mb1 = 3, the rest as Experiment 1
        k1: 5.0
        k2: 10.0
        mb1: 3.0
        mb2: 4.0
        zeta11: 0.1
        zeta12: 0.1
        zeta21: 0.1
        zeta22: 1.0
        lambda0: 90.0
        sigma_theta: 1.0
        varsigma_theta: 2.0
        planner:
          valve_a: 701.8
          valve_b: 108.6
          valve_c: 730.3
          moving_mass_kg: 0.8
          acceleration_filter_s: 0.01
          rate_filter_s: 0.05         # s; 0.005 lets the contact transient push z2 past mb2 (measured)
          inverse_hysteresis:         # from `python -m pam_tools.calibrate.hysteresis` (config/cylinder_force_hysteresis.yaml)
            k_h: 0.06000000000000001
            thresholds: [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875]
            poly: [0.4311629299813312, 0.0630945937046774, -0.006568894241602867, -0.0035583105260201396, 0.0006996110409009555]
            weights: [0.43116292998133104, -0.3446425420580503, -0.0034203672942319787, -0.07320823932037578, -0.026486678297154554, -0.002987300817616341, 0.0, -0.03956323369092815]
      pressure_pid:
        law: pressure_pid             # the paper's comparison PID (Eq. 45): kp 0.2, ki 2.3, kd 1e-4
        kp: 0.2
        ki: 2.3
        kd: 1.0e-4
        planner:
          valve_a: 701.8
          valve_b: 108.6
          valve_c: 730.3
          moving_mass_kg: 0.8
          acceleration_filter_s: 0.01
          rate_filter_s: 0.05         # s; 0.005 lets the contact transient push z2 past mb2 (measured)
          inverse_hysteresis:         # from `python -m pam_tools.calibrate.hysteresis` (config/cylinder_force_hysteresis.yaml)
            k_h: 0.06000000000000001
            thresholds: [0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875]
            poly: [0.4311629299813312, 0.0630945937046774, -0.006568894241602867, -0.0035583105260201396, 0.0006996110409009555]
            weights: [0.43116292998133104, -0.3446425420580503, -0.0034203672942319787, -0.07320823932037578, -0.026486678297154554, -0.002987300817616341, 0.0, -0.03956323369092815]
    scenarios:
      force_steps:
        kind: steps
        times_s: [0.0, 2.0, 5.0]
        values: [0.0, 20.0, 40.0]        # N of contact force
      experiment_1:
        kind: sine_then_sawtooth         # fuzzy-ESO paper Eq. 48, Experiment 1
        amplitude: 26.0
        omega_rad_s: 0.6283185307179586  # pi / 5
        phase_s: 2.5
        switch_s: 5.0
        offset: 15.0
        sawtooth_amplitude: 37.0
      experiment_2:
        kind: sine_with_offset           # Experiment 2 (run with the plant disturbance on from 15 s)
        amplitude: 30.0
        omega_rad_s: 0.5026548245743669  # 4 pi / 25
        phase_s: 3.125
        switch_s: 6.25
        offset: 17.0
        second_amplitude: 21.5
