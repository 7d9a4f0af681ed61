# driver parameters: every key with its default and what it means.
# GENERATED from ctamd_driver.parameters:SCHEMA by `python -m ctamd_runtime.gen_params`: edit the schema, not this file.
#   ros2 run ctamd_driver driver --ros-args --params-file config/driver.yaml
# use_sim_time, control_rate_hz, model_file and model.* are the suite-wide keys: the engine YAML
# (ctamd_bringup/config/engine.yaml) sets them once for every node in its /** section.
# Read-only keys are read once at start-up; (live) keys can be changed with ros2 param set.
driver:
  ros__parameters:
    use_sim_time: true               # follow /clock (true by default: this node runs in the suite's simulated time; false runs it on wall time)
    control_rate_hz: 20000.0         # control (lock-step) rate of the suite [Hz] (1.0 … 1000000.0)
    model_file: ''                   # engine model: a ctamd_model YAML or a ROS params file with a /** `model` section ('' = ctamd_model's config/actuator.yaml)
    # model.*: 20 optional keys, unset by default (listed in the README table)
    plan_method: ''                  # planner method to request ('' = the planner's default) (one of '', 'nelder_mead', 'reference', 'baseline')
    valve_names: ['']                # valves in ActuatorState order ([''] = take them from the first actuator state)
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
    wait_for_subscribers: 1          # answer the first actuator state only once actuator/command has this many subscribers (the sim, plus a recorder that must not miss a step) (≥ 0)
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
    stale_check_period: 0.05         # stale-state watchdog period (wall clock) [s] (≥ 0.001)
    plan_request_period: 0.1         # planner request timer period (wall clock) [s] (≥ 0.001)
