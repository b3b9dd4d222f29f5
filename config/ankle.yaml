# Antagonistic ankle exoskeleton CoRAnT -- CoRAnT paper (Merola et al., Mechatronics 2018).
# Two Festo MAS-20-200N on an 80 mm pulley, HEDM-5500 encoder, two MPPE-3 regulators 0-6 bar,
# 50 Hz control, pressure cap 5.7 bar. SI units: Pa (gauge), m, rad, N, s.
/**:
  ros__parameters:
    rig:
      name: ankle
      description: "Antagonistic ankle exoskeleton (two MAS-20 on a pulley), CoRAnT paper"
      namespace: /pam
      outputs: [ankle]                # rad, clockwise positive (CoRAnT paper Fig. 3)
      chambers: [biceps, triceps]
      limits:
        pressure_min_pa: 0.0
        pressure_max_pa: 570000.0     # 5.7 bar: the paper's cap (regulators go to 6 bar)
        pressure_slew_pa_per_s: 2.0e+6
        safe_pressure_pa: 0.0
        output_min: [-0.6]            # rad; the pulley geometry allows +-pi/6 = 0.52 rad
        output_max: [0.6]
      timing:
        control_rate_hz: 50.0         # the paper's ATmega 328 loop
        integration_step_s: 0.001
        mode: lockstep
        lockstep_timeout_s: 2.0
      watchdog:
        stale_periods: 1        # safe within 2 control periods of the last good command (schema: at most 1)
        stale_action: safe
      defaults:
        controller: computed_torque_pid
        scenario: sinusoid_0p5hz
        duration_s: 10.0
    plant:
      model: ankle
      seed: 3
      sensors:
        position:
          resolution: 0.001534        # rad; 1024 lines x4 quadrature = 4096 counts/rev (interpretation)
          noise_std: 0.0
        pressure:
          resolution: 100.0           # Pa
          noise_std: 0.0
        velocity_filter_s: 0.03
      params:
        pulley_radius_m: 0.04         # 80 mm pulley
        link_inertia_kg_m2: 0.0023    # I_l of CoRAnT (CAD)
        foot_inertia_kg_m2: 0.004     # chosen: 1.2 kg at 6 cm plus the foot's own inertia
        # Table 1 read literally gives a 16 m contraction (f/k at 3 bar) and 6.3 kN at 3 bar.
        # Reading used: constant terms per mm (k0 N/mm, b0 N s/mm), slopes k1, b1 in N/m and
        # N s/m per bar, f1 per MPa. It gives 642 N at 3 bar and 1269 N blocked force at 6 bar
        # (MAS-20: 1500 N max), deflation damping that reaches zero exactly at the 5.7 bar cap
        # (1.31 N s/mm / 0.230 N s/mm/bar... = 5.7 bar), and delta of Eq. 5c > 0 (16.5 N m/bar):
        # with f1/k1 per mm, delta would be negative and Eq. 6 would push the wrong way.
        force_n: 14.89                # f0
        force_n_per_pa: 2.09e-3       # f1 = 2090 N/MPa
        stiffness_n_per_m: 4820.0     # k0 = 4.82 N/mm
        stiffness_n_per_m_pa: 1.31e-3 # k1 = 131 N/m per bar
        damping_inflation_n_s_per_m: 1220.0    # b0i = 1.22 N s/mm
        damping_inflation_n_s_per_m_pa: 1.35e-3  # b1i = 135 N s/m per bar
        damping_deflation_n_s_per_m: 1310.0    # b0d = 1.31 N s/mm
        damping_deflation_n_s_per_m_pa: -2.30e-3 # b1d = -230 N s/m per bar
        joint_viscous_n_m_s_per_rad: 0.02      # zeta of Eq. 3 (not in the paper)
        joint_coulomb_n_m: 0.05                # bearing friction (not in the paper)
        joint_coulomb_velocity_rad_s: 0.01
        foot_mass_kg: 1.2             # foot of a 53 kg subject (about 0.8 kg) + orthotic shoe
        foot_com_m: 0.06
        patient_stiffness_n_m_per_rad: 1.0     # relaxed passive ankle of a light subject (chosen)
        patient_damping_n_m_s_per_rad: 0.05
        regulator_time_constant_s: 0.03        # MPPE-3 (assumption)
    daq:                              # plant_daq: CoRAnT wiring (ATmega in the paper; here a USB-6215)
      backend: nidaqmx
      device: Dev1
      read_timeout_s: 0.05
      stuck_periods: 0
      analog_inputs:
        biceps_pressure:              # MPPE-3 pressure feedback, 0-10 V = 0-6 bar
          physical: ai0
          role: pressure
          index: 0
          units_per_volt: 60000.0
          min_v: 0.0
          max_v: 10.0
          plausible_min: -20000.0
          plausible_max: 650000.0
        triceps_pressure:
          physical: ai1
          role: pressure
          index: 1
          units_per_volt: 60000.0
          min_v: 0.0
          max_v: 10.0
          plausible_min: -20000.0
          plausible_max: 650000.0
      encoder:
        ankle_encoder:                # HEDM-5500 J14, 1024 lines, X4 decoding
          physical: ctr0
          counts_per_rev: 4096
          output_index: 0
      analog_outputs:
        biceps:                       # MPPE-3 setpoint, 0-10 V = 0-6 bar
          physical: ao0
          pa_per_volt: 60000.0
          min_v: 0.0
          max_v: 9.5                  # 5.7 bar cap, also in volts
        triceps:
          physical: ao1
          pa_per_volt: 60000.0
          min_v: 0.0
          max_v: 9.5
    controllers:
      pid:
        law: pid
        kp_pa_per_unit: 8.0e+5           # Pa per rad on dp (p_b = p0 + dp, p_t = p0 - dp); tuned in-process
        ki_pa_per_unit_s: 4.0e+6
        kd_pa_s_per_unit: 0.0
        derivative_filter_s: 0.04
        output_min_pa: -270000.0      # dp: keeps p_t >= 0.3 bar and p_b <= 5.7 bar
        output_max_pa: 270000.0
        chamber_bias_pa: [300000.0, 300000.0]  # p0 = 3 bar (CoRAnT paper Section 5)
        chamber_gain: [1.0, -1.0]
      computed_torque_pid:
        law: computed_torque_pid      # CoRAnT paper Eq. 6 + PID (Table 2, read in SI)
        compensation: true
        initial_pressure_pa: 300000.0 # p0 = 3 bar
        pulley_radius_m: 0.04
        link_inertia_kg_m2: 0.0023    # the paper's nominal I_l (the foot is unknown to the law)
        force_n_per_pa: 2.09e-3       # Table 1, same reading as the plant block
        stiffness_n_per_m: 4820.0
        stiffness_n_per_m_pa: 1.31e-3
        damping_inflation_n_s_per_m: 1220.0
        damping_inflation_n_s_per_m_pa: 1.35e-3
        damping_deflation_n_s_per_m: 1310.0
        damping_deflation_n_s_per_m_pa: -2.30e-3
        gravity_torque_n_m: 0.706     # nominal foot: 1.2 kg * 9.81 * 0.06 m
        kp_n_m_per_rad: 30.1          # Table 2 "30.1 bar/deg", read in SI
        kv_n_m_s_per_rad: 2.05
        ki_n_m_per_rad_s: 1.2
        integral_limit_rad_s: 0.5
        derivative_filter_s: 0.02
        pressure_cap_pa: 570000.0
      computed_torque_pid_no_compensation:
        law: computed_torque_pid      # Fig. 6 ablation: the same PID without Eq. 6's compensation
        compensation: false
        initial_pressure_pa: 300000.0
        pulley_radius_m: 0.04
        link_inertia_kg_m2: 0.0023
        force_n_per_pa: 2.09e-3
        stiffness_n_per_m: 4820.0
        stiffness_n_per_m_pa: 1.31e-3
        damping_inflation_n_s_per_m: 1220.0
        damping_inflation_n_s_per_m_pa: 1.35e-3
        damping_deflation_n_s_per_m: 1310.0
        damping_deflation_n_s_per_m_pa: -2.30e-3
        gravity_torque_n_m: 0.706
        kp_n_m_per_rad: 30.1
        kv_n_m_s_per_rad: 2.05
        ki_n_m_per_rad_s: 1.2
        integral_limit_rad_s: 0.5
        derivative_filter_s: 0.02
        pressure_cap_pa: 570000.0
    scenarios:
      sinusoid_0p5hz:
        kind: sinusoid                # 20 deg range (CoRAnT paper Fig. 5)
        low: -0.174533
        high: 0.174533
        frequency_hz: 0.5
      sinusoid_1hz:
        kind: sinusoid
        low: -0.174533
        high: 0.174533
        frequency_hz: 1.0
      step_plus15:
        kind: steps
        times_s: [0.0, 1.0]
        values: [0.0, 0.261799]
      step_minus15:
        kind: steps
        times_s: [0.0, 1.0]
        values: [0.0, -0.261799]
