# ctamd_planner planner_node parameters (see the package README for each one).
#   ros2 run ctamd_planner planner_node --ros-args --params-file $(ros2 pkg prefix ctamd_planner)/share/ctamd_planner/config/planner.yaml
# The suite's engine YAML (ctamd_bringup/config/engine.yaml) may also set model_file and
# control_rate_hz for every node in its /** section.
planner:
  ros__parameters:
    model_file: ''              # '' = ctamd_model's config/actuator.yaml (a ROS params file with a /** model section works too)
    speed_grid_rpm: [1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0]
    cache_dir: ''               # '' = ~/.cache/ctamd_planner
    method: nelder_mead         # nelder_mead | reference | baseline
    sample_rate_hz: 20000.0     # 0 = control_rate_hz
    hump_velocity: 0.12         # m/s over the far hump
    max_evaluations: 15000      # Nelder–Mead budget per solve
    presolve: true              # solve the grid in the background at start-up
    min_speed_rpm: 100.0
    max_speed_rpm: 20000.0
    confirm_with_reference: true
    fallback_to_reference: true
    reference_time_limit: 60.0  # s
    solve_time_limit: 600.0     # s
    request_timeout: 300.0      # s
    solver_threads: 2
    executor_threads: 6
    publish_depth: 8
