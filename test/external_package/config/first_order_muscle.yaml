# A rig of pam-demo-ext's plant model, run by its law: every value chosen for the test, SI units.
/**:
  ros__parameters:
    rig:
      name: first_order_muscle
      description: "One muscle as two first-order lags (pam-demo-ext, simulation)"
      namespace: /pam
      outputs: [contraction]
      chambers: [muscle]
      limits:
        pressure_min_pa: 0.0
        pressure_max_pa: 600000.0
        pressure_slew_pa_per_s: 3.0e+6
        safe_pressure_pa: 0.0
        output_min: [-0.01]
        output_max: [0.1]
      timing:
        control_rate_hz: 100.0
        integration_step_s: 0.001
        mode: lockstep
        lockstep_timeout_s: 2.0
      watchdog:
        stale_periods: 1
        stale_action: safe
      defaults:
        controller: p_ff
        scenario: sinusoid
        duration_s: 10.0
    plant:
      model: first_order_muscle
      seed: 3
      sensors:
        position:
          resolution: 1.0e-5
          noise_std: 1.0e-5
        pressure:
          resolution: 100.0
          noise_std: 0.0
        velocity_filter_s: 0.02
      params:
        gain_m_per_pa: 1.5e-7           # 0.09 m at 6 bar
        time_constant_s: 0.15
        regulator_time_constant_s: 0.03
        force_n_per_pa: 1.0e-3
    controllers:
      p_ff:
        law: p_ff
        kp_pa_per_m: 2.0e+7             # loop gain Kp g = 3
        feedforward_pa_per_m: 6.6666667e+6   # 1 / gain_m_per_pa
        output_min_pa: 0.0
        output_max_pa: 600000.0
      p_ff_soft:
        law: p_ff
        kp_pa_per_m: 5.0e+6             # loop gain 0.75
        feedforward_pa_per_m: 6.6666667e+6
        output_min_pa: 0.0
        output_max_pa: 600000.0
    scenarios:
      sinusoid:
        kind: sinusoid
        low: 0.02
        high: 0.06
        frequency_hz: 0.2
      steps:
        kind: steps
        times_s: [0.0, 2.0, 4.0]
        values: [0.02, 0.05, 0.03]
