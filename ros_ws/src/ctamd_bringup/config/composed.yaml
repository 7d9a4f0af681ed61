# composed parameters: every key with its default and what it means.
# GENERATED from ctamd_bringup.composed_params:COMPOSED by `python -m ctamd_runtime.gen_params`: edit the schema, not this file.
#   ros2 run ctamd_bringup composed --ros-args --params-file config/composed.yaml
# use_sim_time, control_rate_hz, model_file and model.* are the suite-wide keys: the engine YAML
# (ctamd_bringup/config/engine.yaml) sets them once for every node in its /** section.
# Read-only keys are read once at start-up; (live) keys can be changed with ros2 param set.
composed:
  ros__parameters:
    use_sim_time: false                # follow /clock (the suite runs on simulated time; the engine YAML sets it in /**)
    control_rate_hz: 20000.0           # control (lock-step) rate of the suite [Hz] (1.0 … 1000000.0)
    model_file: ''                     # engine model: a ctamd_model YAML or a ROS params file with a /** `model` section ('' = ctamd_model's config/actuator.yaml)
    # model.*: 20 optional keys, unset by default (listed in the README table)
    wait_for_subscribers: 0            # start the loop only once each reliable output (engine/state, valve_events, the actuator topics, controller_state) has this many subscribers (a recorder that must not miss a step) (0 … 64)
    planner_wait_s: 10.0               # at start, wall time to wait for the planner service before time runs without it (on cached plans only) [s] (0.0 … 3600.0)
    hold_for_plans: 'uncovered'        # time stands while a plan request is in flight to an available planner and a valve kind has no covering plan for the engine speed (uncovered), while any is in flight (always: the plans a lock-step pair that never outruns the planner has), or never (one of 'uncovered', 'always', 'never')
    slice_steps: 200                   # steps per loop slice; between slices the node takes speed commands, plans and service calls [steps] (1 … 100000)
    compiled_loop: true                # run the stretches of steps with nothing to publish in the compiled multi-step loop (ctamd_bringup.composed_loop; with the default decimations every step publishes, so none)
    actuator_every: 1                  # publish actuator/state and actuator/command (the in-memory interface, for the bag's traces) every N steps (0 = never) [steps] (0 … 1000000000)
    driver:
      plan_method: ''                  # planner method to request ('' = the planner's default) (one of '', 'nelder_mead', 'reference', 'baseline')
      exhaust_gas_force_peak: 0.0      # known exhaust gas force told to the planner for exhaust opening [N] (≥ 0.0)
      exhaust_gas_force_decay: 0.0     # its decay time constant (0 = planner default) [s] (≥ 0.0)
      timing:
        firing_order: [1, 3, 4, 2]     # firing order (cylinder numbers) (≥ 1)
        exhaust_open_deg: 120.0        # exhaust: crank angle of its cylinder's cycle at which the lift rises through open_ref_fraction [deg]
        exhaust_close_deg: 400.0       # exhaust: lift falls through close_ref_fraction [deg]
        intake_open_deg: 330.0         # intake open angle (same meaning) [deg]
        intake_close_deg: 610.0        # intake close angle (same meaning) [deg]
        open_ref_fraction: 0.5         # lift fraction reached at the open angle (0.05 … 0.95)
        close_ref_fraction: 0.5        # lift fraction passed at the close angle (0.05 … 0.95)
        max_late_deg: 3.0              # an opening later than this is skipped [deg] (≥ 0.0)
        start_guard_deg: 180.0         # first opening after start lies this far ahead [deg] (≥ 0.0)
      gains:
        position_bandwidth_hz: 250.0   # position/velocity PD natural frequency [Hz] (≥ 1.0)
        position_damping: 0.9          # PD damping ratio (0.01 … 10.0)
        disturbance_gain: 1.0          # cancellation of the observed disturbance (0.0 … 1.0)
        fb_epsilon: 0.3                # regularisation of 1/f_e near mid-stroke (fraction of Kt) (0.001 … 10.0)
        fb_current_max: 40.0           # feedback current cap [A] (≥ 0.0)
        current_bandwidth_hz: 1000.0   # current PI crossover [Hz] (≥ 1.0)
        current_margin: 0.95           # current reference limit, fraction of the drive limit (0.01 … 1.0)
        current_guard: 0.98            # one-step current guard, fraction of the drive limit (0.01 … 1.0)
        voltage_margin: 1.0            # voltage limit, fraction of the bus (0.01 … 1.0)
      observer:
        bandwidth_hz: 600.0            # observer bandwidth [Hz] (≥ 1.0)
        disturbance: true              # estimate a lumped disturbance torque
      learning:
        enabled: false                 # cycle-to-cycle iterative learning of the feedforward
        gain: 0.5                      # ILC gain (0.0 … 1.0)
        lead_steps: 2                  # ILC phase lead [steps] (0 … 1000)
        smooth_steps: 5                # ILC zero-phase smoothing width [steps] (1 … 1000)
        max_current: 30.0              # ILC correction limit [A] (≥ 0.0)
      supervisor:
        overcurrent_a: 0.0             # over-current fault level (0 = the drive's limit) [A] (≥ 0.0)
        tracking_tol_m: 0.001          # tracking error tolerance, of lift [m] (1.0e-06 … 0.1)
        tracking_debounce_steps: 3     # consecutive steps beyond it [steps] (≥ 1)
        hard_landing_velocity: 0.6     # hard landing fault level [m/s] (≥ 0.001)
        landing_timeout_s: 0.001       # missed landing after plan end + this [s] (≥ 1.0e-06)
        sensor_nan_steps: 20           # NaN samples in a row before a sensor fault [steps] (≥ 1)
        stale_timeout_s: 2.0           # no actuator state for this long (wall clock): fault [s] (≥ 0.001)
        stale_recovery_steps: 200      # STALE_STATE clears by itself after this many states with every valve latched and healthy (0 = only reset_faults clears it) [steps] (≥ 0)
      precharge: true                  # ramp the coil to the plan's starting current before it starts
      precharge_voltage_fraction: 0.8  # pre-charge voltage, fraction of the bus (0.05 … 1.0)
      latch_confirm_steps: 2           # contact flag steps that end a transition [steps] (1 … 1000)
      landing_allowance_s: 0.001       # time budgeted for bounce and latch after a plan's end (dwell check) [s] (0.0 … 0.1)
      start_enabled: true              # run valve events from the start
      plans:
        deadband_rpm: 2.0              # re-plan unless the plan used at the speed was made for [speed, speed + deadband]; the deadband is the larger of this and plans.deadband_frac of the speed (asked for at speed + deadband/2); a provisional plan there is asked for again (plans.retry_min .. retry_max back-off) until its exact plan replaces it [rpm] (≥ 0.0)
        deadband_frac: 0.0005          # ... or this fraction of it (0.05 %: a plan made for a speed that much above costs < 1 % more ohmic loss than the exact one, docs/nodes.md) (0.0 … 1.0)
        request_timeout: 60.0          # a plan request without answer fails after (wall clock) [s] (≥ 0.001)
        retry_min: 0.5                 # first retry after a failed request (or a provisional answer) [s] (≥ 0.001)
        retry_max: 8.0                 # longest retry backoff (doubling from plans.retry_min) [s] (≥ 0.001)
        prefetch_rpm: [6000.0]         # speeds to request at start (a covering plan early) [rpm] (≥ 1.0)
        max_samples: 20000             # a planner answer with more samples per channel is rejected unread (1 s at 20 kHz; a transition takes a few ms) [samples] (≥ 3)
        require_digest_match: true     # reject plans made with another model or without a digest
      max_speed_rpm: 20000.0           # engine-speed commands above are rejected [rpm] (≥ 1.0)
      controller_state_decimation: 20  # publish controller_state every N steps (0 = never) (≥ 0)
      diagnostics_period: 1.0          # /diagnostics period (wall clock) [s] (≥ 0.001)
      plan_request_period: 0.1         # planner request timer period (wall clock) [s] (≥ 0.001)
    sim:
      joint_states_every: 10           # publish joint_states every N steps (0 = never) (0 … 1000000000) (live)
      engine_state_every: 1            # publish engine/state every N steps (0 = never) (0 … 1000000000) (live)
      max_speed_rpm: 20000.0           # engine/command speeds above are rejected (the driver's rule) [rpm] (1.0 … 1000000.0)
      clock:
        rate_hz: 1000.0                # /clock messages per simulated second: every 1/(rate·dt) steps, a whole number (the control rate or more: every step); the lock-step pair works from step indices [Hz] (0.001 … 1000000000.0)
      control_dt: 0.0                  # control step, the lock-step period (0 = 1/control_rate_hz; set, it wins) [s] (0.0 … 0.01)
      substeps: 4                      # RK4 sub-steps per control step (1 … 256)
      backend: 'auto'                  # integrator backend: numpy (reference), numba (compiled, same algorithm), auto (numba when installed and the torque shapes are sinusoidal) (one of 'auto', 'numpy', 'numba')
      valves:
        cylinders: 4                   # number of cylinders (1 … 16)
        firing_order: [1, 3, 4, 2]     # firing order (cylinder numbers); cylinder i fires at position·720/cylinders crank deg
        intake: ['a', 'b']             # intake valve suffixes per cylinder
        exhaust: ['a', 'b']            # exhaust valve suffixes per cylinder
        names: ['']                    # explicit valve list/order, names cyl<N>_<intake|exhaust>_<x> ([''] or [] = all)
      initial_position: 'seat'         # where every valve starts, latched at zero current (one of 'seat', 'stop')
      drive:
        topology: ''                   # drive topology ('' = model file) (one of '', 'h_bridge', 'asymmetric_half_bridge', 'single_switch')
        bus_voltage: 0.0               # bus voltage (0 = model file) [V] (0.0 … 1000.0)
        current_limit: 0.0             # over-current trip level (0 = model file) [A] (0.0 … 10000.0)
        current_sign: 0                # current sign of the one-sign topologies, +1/-1 (0 = model file) (-1 … 1)
        clamp_voltage: 0.0             # single-switch turn-off clamp (0 = model file) [V] (0.0 … 1000.0)
        pwm: false                     # resolve PWM switching at sub-step level instead of the averaged voltage
        pwm_frequency: 20000.0         # PWM carrier frequency (centre-aligned) [Hz] (1.0 … 10000000.0)
      contact:
        restitution: 0.1               # coefficient of restitution at the seat and the stop (0.0 … 0.99)
        latch_velocity: 0.002          # rebound speed below which the valve latches [m/s] (0.0 … 10.0)
        bounce_band: 0.1               # an impact is a new landing only after the valve was this fraction of full lift away from that contact; others are bounces (0.0 … 1.0)
      friction:
        viscous: 0.0                   # viscous friction at the rotor [N·m·s/rad] (0.0 … 1000.0)
        coulomb: 0.0                   # Coulomb friction at the rotor (smoothed by tanh) [N·m] (0.0 … 1000.0)
        coulomb_smoothing: 0.5         # tanh velocity scale of the Coulomb friction [rad/s] (1.0e-06 … 1000000.0)
      gas:
        force_peak: 0.0                # exhaust gas force on the valve when it leaves its seat (0 = off) [N] (0.0 … 100000.0)
        decay: 0.0003                  # decay time constant of the gas force [s] (1.0e-06 … 1.0)
        window_start_deg: 90.0         # the gas force can start from this crank angle after the cylinder's firing TDC [deg] (0.0 … 720.0)
        window_end_deg: 270.0          # ... until this crank angle after firing TDC [deg] (0.0 … 720.0)
        loads_seat: false              # true: inside the window the full gas force presses the closed valve on its seat, so the coil must overcome it to crack the valve open (the planner's gas model); false: the force only starts when the valve leaves its seat
      mismatch:
        Kc: 1.0                        # plant Kc / nominal (0.01 … 100.0)
        Kt: 1.0                        # plant Kt / nominal (0.01 … 100.0)
        R: 1.0                         # plant R / nominal (0.01 … 100.0)
        L: 1.0                         # plant L / nominal (0.01 … 100.0)
        J: 1.0                         # plant J_eq / nominal (rotor and valve inertia) (0.01 … 100.0)
      sensors:
        encoder_bits: 0                # encoder resolution, bits per mechanical revolution (0 = ideal) (0 … 32)
        current_noise: 0.0             # current-sensor noise, rms (seeded Gaussian) [A] (0.0 … 1000.0)
        measure_velocity: true         # publish the true rotor speed (false: NaN, the driver must estimate)
        seed: 0                        # seed of the sensor-noise generator (reset() restarts it) (0 … 2147483647)
      crank:
        initial_speed_rpm: 6000.0      # engine speed and speed command at start [rpm] (0.001 … 100000.0)
        rate_limit: 5000.0             # engine speed rate limit [rpm/s] (0.001 … 1000000000.0)
        initial_angle_deg: 0.0         # crank angle at start (0 = cylinder 1 firing TDC) [deg] (0.0 … 720.0)
      faults:
        stuck: ['']                    # valves that do not move
        open_circuit: ['']             # valves with an open coil (I = 0)
        sensor_dropout: ['']           # valves whose measurements freeze
        overcurrent_trip: ['']         # valves whose drive starts tripped (de-energised)
      impact_log_max: 100000           # impacts kept in EngineSim.impacts (oldest dropped) (0 … 100000000)
