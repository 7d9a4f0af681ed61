# ctamd_sim parameters (ROS params file; also EngineSim.from_yaml).
# Every key is optional; these are the defaults.  SI units.
sim_node:
  ros__parameters:
    # node wiring (sim_node.py)
    mode: lock_step             # lock_step | free_run
    watchdog_timeout: 1.0       # s wall without a command -> hold 0 V, flag, advance slowly
    watchdog_step_period: 0.1   # s wall per step while the watchdog holds (lock-step)
    republish_period: 0.25      # s wall: re-publish the waiting state (lost message / late subscriber)
    free_run_real_time_factor: 0.05   # free_run: simulated s per wall s
    free_run_tick: 0.01         # free_run: wall timer period, s
    joint_states_every: 10      # publish joint_states every N steps (0 = never)
    engine_state_every: 1       # publish engine/state every N steps (0 = never)
    diagnostics_period: 1.0     # s wall
    wait_for_subscribers: 1     # lock_step: hold the first state until actuator/state has this many subscribers
    parameter_services: true    # false: no ros2-param services (leaner executor wait set), read at start-up
    # the engine (ctamd_sim/config.py)
    model_file: ''                      # ctamd_model parameter YAML ('' = ctamd_model's config/actuator.yaml)
    control_dt: 5.0e-05                  # control step, s (the lock-step period; default 20 kHz)
    control_rate_hz: 0.0                # control rate, Hz; > 0 overrides control_dt (shared in /**)
    substeps: 4                         # RK4 sub-steps per control step
    backend: 'auto'                     # integrator: numpy (reference) | numba (compiled, optional) | auto
    initial_position: 'seat'            # where every valve starts, latched at zero current
    impact_log_max: 100000              # impacts kept in EngineSim.impacts (oldest dropped)
    valves:
      cylinders: 4                      # number of cylinders
      firing_order: [1, 3, 4, 2]        # firing order (cylinder numbers); cylinder i fires at position·720/cylinders crank deg
      intake: ['a', 'b']                # intake valve suffixes per cylinder
      exhaust: ['a', 'b']               # exhaust valve suffixes per cylinder
      names: ['']                       # explicit valve list/order, names cyl<N>_<intake|exhaust>_<x> ([''] or [] = all)
    drive:
      topology: ''                      # h_bridge | asymmetric_half_bridge | single_switch ('' = model file)
      bus_voltage: 0.0                  # bus voltage, V (0 = model file)
      current_limit: 0.0                # over-current trip level, A (0 = model file)
      current_sign: 0                   # current sign of the one-sign topologies, +1/-1 (0 = model file)
      clamp_voltage: 0.0                # single-switch turn-off clamp, V (0 = model file)
      pwm: false                        # resolve PWM switching at sub-step level instead of the averaged voltage
      pwm_frequency: 20000.0            # PWM carrier frequency, Hz (centre-aligned)
    contact:
      restitution: 0.1                  # coefficient of restitution at the seat and the stop
      latch_velocity: 2.0e-03            # rebound speed below which the valve latches, m/s
      bounce_band: 0.1                  # an impact is a new landing only after the valve was this fraction of full lift away from that contact; others are bounces
    friction:
      viscous: 0.0                      # viscous friction at the rotor, N·m·s/rad
      coulomb: 0.0                      # Coulomb friction at the rotor, N·m (smoothed by tanh)
      coulomb_smoothing: 0.5            # tanh velocity scale of the Coulomb friction, rad/s
    gas:
      force_peak: 0.0                   # exhaust gas force on the valve when it leaves its seat, N (0 = off)
      decay: 3.0e-04                     # decay time constant of the gas force, s
      window_start_deg: 90.0            # the gas force can start from this crank angle after the cylinder's firing TDC, deg
      window_end_deg: 270.0             # ... until this crank angle after firing TDC, deg
      loads_seat: false                 # true: in the window the full force presses the closed valve on its seat (the planner's gas model)
    mismatch:
      Kc: 1.0                           # plant Kc / nominal
      Kt: 1.0                           # plant Kt / nominal
      R: 1.0                            # plant R / nominal
      L: 1.0                            # plant L / nominal
      J: 1.0                            # plant J_eq / nominal (rotor and valve inertia)
    sensors:
      encoder_bits: 0                   # encoder resolution, bits per mechanical revolution (0 = ideal)
      current_noise: 0.0                # current-sensor noise, A rms (seeded Gaussian)
      measure_velocity: true            # publish the true rotor speed (false: NaN, the driver must estimate)
      seed: 0                           # seed of the sensor-noise generator (reset() restarts it)
    crank:
      initial_speed_rpm: 6000.0         # engine speed and speed command at start, rpm
      rate_limit: 5000.0                # engine speed rate limit, rpm/s
      initial_angle_deg: 0.0            # crank angle at start, deg (0 = cylinder 1 firing TDC)
    faults:
      stuck: ['']                       # valves that do not move
      open_circuit: ['']                # valves with an open coil (I = 0)
      sensor_dropout: ['']              # valves whose measurements freeze
      overcurrent_trip: ['']            # valves whose drive starts tripped (de-energised)
