# The engine: one ROS 2 parameter file for every node of the suite.
# `/**` holds what all nodes share: simulated time, the control rate and the
# actuator/drive/limits model (ctamd_model.SuiteParams reads `model` from here;
# ctamd_bringup's run tooling points every node's model_file at this file).
/**:
  ros__parameters:
    use_sim_time: true
    control_rate_hz: 20000.0
    model_file: ''          # '' = this file's `model` section via the bringup, else ctamd_model defaults
    model:
      actuator:
        J: 8.75e-6            # kg·m²
        m: 0.040              # kg
        r: 0.0129             # m
        poles: 10
        Kt: 0.0345            # N·m/A
        Kc: 1.4               # N·m
        R: 0.0678             # Ω
        L: 129.0e-6           # H
        hump_e_deg: 90.0
        stop_margin_e_deg: 2.0
      drive:
        bus_voltage: 24.0     # V
        current_limit: 100.0  # A
        topology: h_bridge    # h_bridge | asymmetric_half_bridge | single_switch
        current_sign: -1
        clamp_voltage: 24.0   # V
      limits:
        ref_rpm: 6000.0
        t_5_95_at_ref: 3.5e-3
        max_total_crank_deg: 240.0
        landing_velocity_max: 0.3
        min_lift: 8.0e-3

planner:
  ros__parameters:
    # The grid the driver's covering rule picks from (a plan for n rpm serves every speed <= n).
    speed_grid_rpm: [1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0]
    cache_dir: ''             # '' = ~/.cache/ctamd_planner (keyed by the model hash: a changed YAML re-solves)
    method: nelder_mead
    max_evaluations: 30000
    presolve: true

sim:
  ros__parameters:
    mode: lock_step
    substeps: 4
    joint_states_every: 20    # JointState for standard tools at 1 kHz
    crank:
      rate_limit: 60000.0     # rpm/s: a sweep within a fraction of a simulated second

driver:
  ros__parameters:
    plan_method: nelder_mead
    plans:
      prefetch_rpm: [1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0]
    learning:
      enabled: false
