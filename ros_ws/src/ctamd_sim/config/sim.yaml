# sim parameters: every key with its default and what it means.
# GENERATED from ctamd_sim.parameters:SCHEMA by `python -m ctamd_runtime.gen_params`: edit the schema, not this file.
#   ros2 run ctamd_sim sim --ros-args --params-file config/sim.yaml
# use_sim_time, control_rate_hz, model_file and model.* are the suite-wide keys: the engine YAML
# (ctamd_bringup/config/engine.yaml) sets them once for every node in its /** section.
# Read-only keys are read once at start-up; (live) keys can be changed with ros2 param set.
sim:
  ros__parameters:
    use_sim_time: false              # follow /clock (the suite runs on simulated time; the engine YAML sets it in /**)
    control_rate_hz: 20000.0         # control (lock-step) rate of the suite [Hz] (1.0 … 1000000.0)
    model_file: ''                   # engine model: a ctamd_model YAML or a ROS params file with a /** `model` section ('' = ctamd_model's config/actuator.yaml)
    # model.*: 20 optional keys, unset by default (listed in the README table)
    mode: 'lock_step'                # lock_step (wait for each command) | free_run (wall timer, hold last command) (one of 'lock_step', 'free_run')
    watchdog_timeout: 1.0            # wall time without a command before the sim holds 0 V and flags watchdog_tripped [s] (0.001 … 3600.0)
    watchdog_step_period: 0.1        # wall time per step while the watchdog holds (lock_step) [s] (0.001 … 60.0)
    republish_period: 0.25           # wall time between re-publications of the state a command is awaited for [s] (0.001 … 60.0)
    free_run_real_time_factor: 0.05  # free_run: simulated s per wall s (1.0e-06 … 100.0)
    free_run_tick: 0.01              # free_run: wall timer period [s] (0.0001 … 10.0)
    joint_states_every: 10           # publish joint_states every N steps (0 = never) (0 … 1000000000) (live)
    engine_state_every: 1            # publish engine/state every N steps (0 = never) (0 … 1000000000) (live)
    diagnostics_period: 1.0          # wall time between /diagnostics messages [s] (0.01 … 3600.0)
    wait_for_subscribers: 1          # lock_step: publish the first state only once actuator/state has this many subscribers (the driver, plus a recorder that must not miss a step) (0 … 64)
    max_speed_rpm: 20000.0           # engine/command speeds above are rejected (the driver's rule) [rpm] (1.0 … 1000000.0)
    parameter_services: true         # offer the ROS parameter services (ros2 param); false takes 6 services out of the executor's wait set, for speed (read from the command line / params file before the node exists)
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
