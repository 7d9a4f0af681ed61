# ctamd_planner node parameters (node not built yet; see README).
planner:
  ros__parameters:
    model_file: ''              # '' = ctamd_model's config/actuator.yaml
    speed_grid_rpm: [500.0, 1000.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0]
    cache_dir: ''
    method: nelder_mead         # nelder_mead | reference | baseline
    sample_rate_hz: 20000.0
    hump_velocity: 0.12         # m/s over the far hump
