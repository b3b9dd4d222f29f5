# Single vertical PAM with load -- CFTOC paper (Andrikopoulos et al., IEEE TIE 2014).
# Festo MXAM-40-AA (40 mm inner diameter, 305 mm nominal length, 840 g, 0-6 bar),
# VPPM proportional regulator, SOEL laser distance sensor, NI USB-6215.
# A ROS 2 parameter file: `ros2 run pam_rigs <node> --ros-args --params-file` this file.
# SI units throughout: Pa (gauge), m, N, s.
/**:
  ros__parameters:
    rig:
      name: single_pam
      description: "Vertical Festo MXAM-40 with load, CFTOC paper"
      namespace: /pam
      outputs: [contraction]          # m, contraction from the loaded rest length (point a of Fig. 6)
      chambers: [muscle]
      limits:
        pressure_min_pa: 0.0
        pressure_max_pa: 600000.0     # 6 bar: the MXAM-40 operating range
        pressure_slew_pa_per_s: 3.0e+6  # 30 bar/s; VPPM full-scale step in about 0.2 s (assumption)
        safe_pressure_pa: 0.0         # vent: the load hangs on the relaxed muscle
        output_min: [-0.01]
        output_max: [0.11]            # m; Eq. 1 holds below 0.1107 m (the largest contraction, l0 = 0.305 m, 25 deg)
      timing:
        control_rate_hz: 100.0
        integration_step_s: 0.001
        mode: lockstep
        lockstep_timeout_s: 2.0
      watchdog:
        stale_periods: 1        # safe within 2 control periods of the last good command (schema: at most 1)
        stale_action: safe
      defaults:
        controller: pid
        scenario: steps
        duration_s: 30.0
    plant:
      model: single_pam
      seed: 1
      sensors:
        position:
          resolution: 1.0e-5          # m; 10 um laser resolution (assumption, not in the paper)
          noise_std: 1.0e-5           # m
        pressure:
          resolution: 100.0           # Pa; 1 mbar
          noise_std: 0.0
        velocity_filter_s: 0.02       # s; velocity from the differentiated laser signal
      params:
        nominal_length_m: 0.305
        initial_radius_m: 0.02        # interpretation: r0 = half the 40 mm inner diameter
        initial_braid_angle_rad: 0.4363   # 25 deg: not in the paper; gives max contraction 36 % (Eq. 1)
        mass_kg: 0.84
        load_force_n: 4.12            # half the muscle's weight, 0.5 * 0.84 kg * 9.81 m/s^2
        # Tables over 0..6 bar. S, friction chosen so Eq. 1-2 reproduce the five Fig. 6 step
        # points exactly (a 0, b 80.56, c 1.3, d 91.59, e 84.70 mm); D for time constants
        # of 0.4-1.9 s ("of the order of a second", Section IV-A).
        table_pressure_pa: [0.0, 100000.0, 200000.0, 300000.0, 400000.0, 500000.0, 600000.0]
        spring_n_per_m: [8370.0, 8203.0, 8035.0, 7868.0, 7963.0, 8059.0, 8154.0]
        damping_inflation_n_s_per_m: [25000.0, 25000.0, 25000.0, 25000.0, 25000.0, 25000.0, 25000.0]
        damping_deflation_n_s_per_m: [15000.0, 15000.0, 15000.0, 15000.0, 15000.0, 15000.0, 15000.0]
        friction_n: [15.0, 32.6, 50.2, 67.8, 85.4, 103.0, 120.6]  # braid friction grows with pressure
        presliding_m: 0.0005
        regulator_time_constant_s: 0.05   # VPPM-8L first-order lag (assumption)
    daq:                              # plant_daq: NI USB-6215 wiring of the CFTOC rig (docs/tutorials/real_rig.md)
      backend: nidaqmx                # `fake` = the simulated plant behind the same calls (tests)
      device: Dev1
      read_timeout_s: 0.05
      stuck_periods: 0                # a noisy laser never repeats; 0 = stuck check off
      analog_inputs:
        contraction:                  # SOEL-RTD laser, analog 0-10 V over 0-100 mm (assumption)
          physical: ai0
          role: output
          index: 0
          units_per_volt: 0.01
          min_v: 0.0
          max_v: 10.0
          plausible_min: -0.01
          plausible_max: 0.12
        muscle_pressure:              # VPPM pressure feedback, 0-10 V = 0-6 bar
          physical: ai1
          role: pressure
          index: 0
          units_per_volt: 60000.0
          min_v: 0.0
          max_v: 10.0
          plausible_min: -20000.0
          plausible_max: 650000.0
      analog_outputs:
        muscle:                       # VPPM setpoint input, 0-10 V = 0-6 bar (Festo default line)
          physical: ao0
          pa_per_volt: 60000.0
          offset_v: 0.0
          min_v: 0.0
          max_v: 10.0
    controllers:
      pid:
        law: pid
        kp_pa_per_unit: 5.0e+7           # 0.5 bar per mm; tuned in-process
        ki_pa_per_unit_s: 1.0e+8
        kd_pa_s_per_unit: 0.0
        derivative_filter_s: 0.02
        feedforward_pa: 0.0
        output_min_pa: 0.0
        output_max_pa: 600000.0
      pid_fallback:
        law: pid                      # a gentler PI kept in hot standby as the fallback
        kp_pa_per_unit: 2.0e+7
        ki_pa_per_unit_s: 4.0e+7
        kd_pa_s_per_unit: 0.0
        derivative_filter_s: 0.02
        feedforward_pa: 0.0
        output_min_pa: 0.0
        output_max_pa: 600000.0
      cftoc:
        law: cftoc                    # CFTOC paper: Eq. 5 feedforward + explicit CFTOC, E = 6, N = 3
        solver: explicit
        operating_points: 6
        horizon: 3
        # V on [x - x_ref, x']: the paper's 1e6 on the position, 1e4 on the velocity. With the
        # paper's 1e6 I on both the steps settle 5-8 s (0.06 m: not within 2 % in 10 s), 1.1-2.7 %
        # short (the braid friction stops the slow approach); with 1e4: 1.6-1.9 s, 0.1 % (docs/papers.md)
        state_weight: [1.0e+6, 1.0e+4]
        output_weight: [1.0e+6, 1.0e+4]  # Vy, the same reading; U = 1e-4 per kPa^2, W: lqr_bound (see law)
        nominal_length_m: 0.305       # the law's own Eq. 1 model (same muscle)
        initial_radius_m: 0.02
        initial_braid_angle_rad: 0.4363
        model_mismatch: false         # true: the muscle above differs from plant.params on purpose
        mass_kg: 0.84
        load_force_n: 4.12
        # S(P), D(P) per mode from the paper's Eq. 20-23 procedure on the simulated rig:
        # `python -m pam_tools.calibrate.pwa config/single_pam.yaml`
        table_pressure_pa: [50000.0, 100000.0, 150000.0, 200000.0, 250000.0, 300000.0, 350000.0, 400000.0, 450000.0, 500000.0, 550000.0, 600000.0]
        spring_inflation_n_per_m: [8976.2, 8816.3, 8765.0, 8738.6, 8721.9, 8709.6, 8833.9, 8959.7, 9086.9, 9214.8, 9342.6, 9470.7]
        damping_inflation_n_s_per_m: [17054.9, 12607.3, 10079.7, 8563.8, 7413.6, 6532.2, 6007.1, 5465.4, 5088.7, 4791.7, 4577.9, 4356.5]
        spring_deflation_n_per_m: [7680.6, 7633.2, 7510.3, 7368.6, 7219.9, 7067.6, 7041.6, 7064.8, 7443.8, 8064.8, 8754.6, 9470.7]
        damping_deflation_n_s_per_m: [14132.4, 14121.4, 13894.0, 13631.9, 13356.9, 13075.1, 13026.9, 13069.8, 13770.9, 14920.0, 16283.5, 17615.5]
      cftoc_e11:
        law: cftoc                    # the same with E = 11, solved online (the same PWA problem):
        # its explicit table (solver: explicit) builds with `python -m pam_tools.calibrate.build_cftoc`, but
        # did not finish on a shared 2-core machine (measured; docs/papers.md, CFTOC)
        solver: online
        operating_points: 11
        horizon: 3
        state_weight: [1.0e+6, 1.0e+4]
        output_weight: [1.0e+6, 1.0e+4]
        nominal_length_m: 0.305       # the law's own Eq. 1 model (same muscle)
        initial_radius_m: 0.02
        initial_braid_angle_rad: 0.4363
        model_mismatch: false         # true: the muscle above differs from plant.params on purpose
        mass_kg: 0.84
        load_force_n: 4.12
        # S(P), D(P) per mode from the paper's Eq. 20-23 procedure on the simulated rig:
        # `python -m pam_tools.calibrate.pwa config/single_pam.yaml`
        table_pressure_pa: [50000.0, 100000.0, 150000.0, 200000.0, 250000.0, 300000.0, 350000.0, 400000.0, 450000.0, 500000.0, 550000.0, 600000.0]
        spring_inflation_n_per_m: [8976.2, 8816.3, 8765.0, 8738.6, 8721.9, 8709.6, 8833.9, 8959.7, 9086.9, 9214.8, 9342.6, 9470.7]
        damping_inflation_n_s_per_m: [17054.9, 12607.3, 10079.7, 8563.8, 7413.6, 6532.2, 6007.1, 5465.4, 5088.7, 4791.7, 4577.9, 4356.5]
        spring_deflation_n_per_m: [7680.6, 7633.2, 7510.3, 7368.6, 7219.9, 7067.6, 7041.6, 7064.8, 7443.8, 8064.8, 8754.6, 9470.7]
        damping_deflation_n_s_per_m: [14132.4, 14121.4, 13894.0, 13631.9, 13356.9, 13075.1, 13026.9, 13069.8, 13770.9, 14920.0, 16283.5, 17615.5]
      cftoc_online:
        law: cftoc                    # E = 6 solved online each step (casadi + daqp, warm-started)
        solver: online
        online_solver: daqp
        operating_points: 6
        horizon: 3
        # V on [x - x_ref, x']: the paper's 1e6 on the position, 1e4 on the velocity. With the
        # paper's 1e6 I on both the steps settle 5-8 s (0.06 m: not within 2 % in 10 s), 1.1-2.7 %
        # short (the braid friction stops the slow approach); with 1e4: 1.6-1.9 s, 0.1 % (docs/papers.md)
        state_weight: [1.0e+6, 1.0e+4]
        output_weight: [1.0e+6, 1.0e+4]  # Vy, the same reading; U = 1e-4 per kPa^2, W: lqr_bound (see law)
        nominal_length_m: 0.305       # the law's own Eq. 1 model (same muscle)
        initial_radius_m: 0.02
        initial_braid_angle_rad: 0.4363
        model_mismatch: false         # true: the muscle above differs from plant.params on purpose
        mass_kg: 0.84
        load_force_n: 4.12
        # S(P), D(P) per mode from the paper's Eq. 20-23 procedure on the simulated rig:
        # `python -m pam_tools.calibrate.pwa config/single_pam.yaml`
        table_pressure_pa: [50000.0, 100000.0, 150000.0, 200000.0, 250000.0, 300000.0, 350000.0, 400000.0, 450000.0, 500000.0, 550000.0, 600000.0]
        spring_inflation_n_per_m: [8976.2, 8816.3, 8765.0, 8738.6, 8721.9, 8709.6, 8833.9, 8959.7, 9086.9, 9214.8, 9342.6, 9470.7]
        damping_inflation_n_s_per_m: [17054.9, 12607.3, 10079.7, 8563.8, 7413.6, 6532.2, 6007.1, 5465.4, 5088.7, 4791.7, 4577.9, 4356.5]
        spring_deflation_n_per_m: [7680.6, 7633.2, 7510.3, 7368.6, 7219.9, 7067.6, 7041.6, 7064.8, 7443.8, 8064.8, 8754.6, 9470.7]
        damping_deflation_n_s_per_m: [14132.4, 14121.4, 13894.0, 13631.9, 13356.9, 13075.1, 13026.9, 13069.8, 13770.9, 14920.0, 16283.5, 17615.5]
    scenarios:
      steps:
        kind: steps
        times_s: [0.0, 10.0, 20.0]
        values: [0.06, 0.08, 0.07]    # m
      step_0p06:
        kind: steps                   # CFTOC paper Fig. 12(a): from rest to 0.06 m
        times_s: [0.0]
        values: [0.06]
      step_0p08:
        kind: steps                   # Fig. 12(b)
        times_s: [0.0]
        values: [0.08]
      step_0p086:
        kind: steps                   # Fig. 12(c)
        times_s: [0.0]
        values: [0.086]
      deflation_0p085_0p075:
        kind: steps                   # Fig. 13: settle at 0.085 m, then deflate to 0.075 m at 10 s
        times_s: [0.0, 10.0]
        values: [0.085, 0.075]
      pulse:
        kind: pulse
        low: 0.07
        high: 0.09
        period_s: 10.0                # 0.1 Hz (Fig. 14)
        duty: 0.5
      sinusoid:
        kind: sinusoid
        low: 0.08
        high: 0.09
        frequency_hz: 0.4             # Fig. 15
      triangle:
        kind: triangle
        low: 0.07
        high: 0.09
        period_s: 10.0
