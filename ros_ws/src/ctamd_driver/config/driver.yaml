# ctamd_driver driver_node parameters — every one, with its default.
#   ros2 run ctamd_driver driver_node --ros-args --params-file $(ros2 pkg prefix ctamd_driver)/share/ctamd_driver/config/driver.yaml
# The suite engine YAML (ctamd_bringup/config/engine.yaml) can carry the same keys under `driver:`
# and model_file / control_rate_hz / use_sim_time under `/**`.  All are read once at start-up.
driver:
  ros__parameters:
    use_sim_time: true          # default true here (lock-step simulated time)
    model_file: ''                               # ctamd_model YAML or ROS params file with a '/**' model section ('' = defaults)
    control_rate_hz: 20000.0                     # control (lock-step) rate, Hz
    plan_method: ''                              # planner method to request ('' = planner default | nelder_mead | reference | baseline)
    valve_names: ['']                            # valves in ActuatorState order ([''] = take them from the first actuator state)
    exhaust_gas_force_peak: 0.0                  # known exhaust gas force told to the planner for exhaust opening, N
    exhaust_gas_force_decay: 0.0                 # its decay time constant, s (0 = planner default)
    precharge: true                              # ramp the coil to the plan's starting current before it starts
    precharge_voltage_fraction: 0.8              # pre-charge voltage, fraction of bus
    latch_confirm_steps: 2                       # contact flag steps that end a transition
    start_enabled: true                          # run valve events from the start
    max_speed_rpm: 20000.0                       # engine-speed commands above are rejected
    controller_state_decimation: 20              # publish controller_state every N steps (0 = never)
    diagnostics_period: 1.0                      # /diagnostics period, wall s
    stale_check_period: 0.05                     # stale-state watchdog period, wall s
    plan_request_period: 0.1                     # planner request timer period, wall s
    timing:
      firing_order: [1, 3, 4, 2]                 # firing order (cylinder numbers)
      exhaust_open_deg: 120.0                    # exhaust: crank deg of its cylinder's cycle at which the lift rises through open_ref_fraction
      exhaust_close_deg: 400.0                   # exhaust: lift falls through close_ref_fraction
      intake_open_deg: 330.0                     # intake open angle (same meaning)
      intake_close_deg: 610.0                    # intake close angle (same meaning)
      open_ref_fraction: 0.5                     # lift fraction reached at the open angle
      close_ref_fraction: 0.5                    # lift fraction passed at the close angle
      max_late_deg: 3.0                          # an opening later than this (crank deg) is skipped
      start_guard_deg: 180.0                     # first opening after start lies this far ahead
    gains:
      position_bandwidth_hz: 250.0               # position/velocity PD natural frequency
      position_damping: 0.9                      # PD damping ratio
      disturbance_gain: 1.0                      # cancellation of the observed disturbance (0..1)
      fb_epsilon: 0.3                            # regularisation of 1/f_e near mid-stroke (fraction of Kt)
      fb_current_max: 40.0                       # feedback current cap, A
      current_bandwidth_hz: 1000.0               # current PI crossover, Hz
      current_margin: 0.95                       # current reference limit, fraction of the drive limit
      current_guard: 0.98                        # one-step current guard, fraction of the drive limit
      voltage_margin: 1.0                        # voltage limit, fraction of the bus
    observer:
      bandwidth_hz: 600.0                        # observer bandwidth, Hz
      disturbance: true                          # estimate a lumped disturbance torque
    learning:
      enabled: false                             # cycle-to-cycle iterative learning of the feedforward
      gain: 0.5                                  # ILC gain (0..1)
      lead_steps: 2                              # ILC phase lead, steps
      smooth_steps: 5                            # ILC zero-phase smoothing width, steps
      max_current: 30.0                          # ILC correction limit, A
    supervisor:
      overcurrent_a: 0.0                         # over-current fault level, A (0 = the drive's limit)
      tracking_tol_m: 0.001                      # tracking error tolerance, m of lift
      tracking_debounce_steps: 3                 # consecutive steps beyond it
      hard_landing_velocity: 0.6                 # hard landing fault level, m/s
      landing_timeout_s: 0.001                   # missed landing after plan end + this, s
      sensor_nan_steps: 20                       # NaN samples in a row before a sensor fault
      stale_timeout_s: 2.0                       # no actuator state for this long (wall s): fault
    plans:
      deadband_rpm: 50.0                         # re-plan when the speed command moves more than this
      deadband_frac: 0.02                        # ... or this fraction of it
      request_timeout: 60.0                      # a plan request without answer fails after, wall s
      retry_min: 0.5                             # first retry after a failed request, s
      retry_max: 8.0                             # longest retry backoff, s
      prefetch_rpm: [6000.0]                     # speeds to request at start (a covering plan early)
      require_digest_match: true                 # reject plans made with another model
