# planner parameters: every key with its default and what it means.
# GENERATED from ctamd_planner.parameters:SCHEMA by `python -m ctamd_runtime.gen_params`: edit the schema, not this file.
#   ros2 run ctamd_planner planner --ros-args --params-file config/planner.yaml
# use_sim_time, control_rate_hz, model_file and model.* are the suite-wide keys: the engine YAML
# (ctamd_bringup/config/engine.yaml) sets them once for every node in its /** section.
# Read-only keys are read once at start-up; (live) keys can be changed with ros2 param set.
planner:
  ros__parameters:
    use_sim_time: false                     # follow /clock (the suite runs on simulated time; the engine YAML sets it in /**)
    control_rate_hz: 20000.0                # control (lock-step) rate of the suite [Hz] (1.0 … 1000000.0)
    model_file: ''                          # engine model: a ctamd_model YAML or a ROS params file with a /** `model` section ('' = ctamd_model's config/actuator.yaml)
    # model.*: 20 optional keys, unset by default (listed in the README table)
    speed_grid_rpm: [1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0]  # engine speeds solved ahead (both directions) when there is no dense map (map.enabled false, or a default method other than nelder_mead) [rpm] (1.0 … 100000.0)
    map:
      enabled: true                         # keep a dense plan map of nelder_mead: nodes every map.step_rpm, built at start-up (presolve), in-between speeds served interpolated at once and polished in the background
      min_rpm: 500.0                        # lowest map node [rpm] (1.0 … 100000.0)
      max_rpm: 7000.0                       # highest map node [rpm] (1.0 … 100000.0)
      step_rpm: 250.0                       # map node spacing (interpolation between nodes stays within 1 % of the exact plan's loss: docs/nodes.md) [rpm] (10.0 … 10000.0)
      polish: true                          # polish every in-between speed served: a short warm-started Nelder–Mead at that speed, cached and published on planned_trajectory
      polish_evaluations: 1500              # Nelder–Mead evaluation budget of one polish (10 … 1000000)
      refine: true                          # after the nodes, polish every interval midpoint into a node too (the spacing halved for ~1/4 of the build time)
      chains: 1                             # continuation chains per direction in the map build. 1: every node warm-starts from its faster neighbour, so one model gives the same map on every run; more chains use more solve workers, but where a chain starts from then depends on timing (1 … 8)
      max_polishes: 4                       # polishes queued at once (beyond: the served plan stays until asked again) (1 … 1000)
      polish_processes: 1                   # worker processes the polishes run in (0: in the solve threads, where the Python around the compiled Nelder–Mead competes with the requests for the GIL) (0 … 8)
    cache_dir: ''                           # folder of the on-disk plan cache ('' = $XDG_CACHE_HOME/ctamd_planner or ~/.cache/ctamd_planner)
    map_file: ''                            # plan map folder (plan_map's --out) whose plans for this model are installed in the cache at start-up ('' = none)
    method: 'nelder_mead'                   # default method of a request that names none (one of 'nelder_mead', 'reference', 'collocation', 'baseline')
    sample_rate_hz: 20000.0                 # default trajectory sample rate (0 = control_rate_hz) [Hz] (0.0 … 1000000.0)
    hump_velocity: 0.12                     # planned valve speed over the far cogging hump [m/s] (0.01 … 0.29)
    time_margin: 0.005                      # plans meet (1 − margin)·the time limits, so the tracked valve keeps slack (undisturbed the driver's timing error is below 0.1 %; with an unplanned 200 N gas force, friction and a 10 % cogging mismatch it reached 0.26 %) (0.0 … 0.19)
    max_evaluations: 15000                  # Nelder–Mead objective evaluation budget per solve (10 … 1000000)
    presolve: true                          # build the map (or solve the speed grid) in the background at start-up
    min_speed_rpm: 100.0                    # lowest engine speed accepted (below: INVALID_REQUEST) [rpm] (1.0 … 100000.0)
    max_speed_rpm: 20000.0                  # highest engine speed accepted (above: INVALID_REQUEST) [rpm] (1.0 … 100000.0)
    confirm_with_reference: true            # confirm a Nelder–Mead failure with the reference optimum before answering INFEASIBLE
    fallback_to_reference: true             # serve the reference plan when Nelder–Mead fails but the reference succeeds
    yardstick: true                         # solve the collocation reference of each newly solved problem (once, cached), so every served plan carries its reference_gap
    reference_time_limit: 60.0              # wall time limit of one reference solve [s] (0.1 … 3600.0)
    solve_time_limit: 600.0                 # wall time limit of one Nelder–Mead solve [s] (0.1 … 36000.0)
    request_timeout: 300.0                  # longest a request waits for its solve (then SOLVER_FAILED; the solve goes on) [s] (0.1 … 36000.0)
    solver_threads: 2                       # solve worker threads (1 … 4)
    executor_threads: 6                     # MultiThreadedExecutor threads (requests waiting on a solve hold one each; 2 stay for cached answers) (3 … 64)
    publish_depth: 8                        # planned_trajectory history kept per (valve kind, direction) for late joiners (8 … 1000)
    service_queue_depth: 256                # plan_trajectory request queue (a burst beyond it would be dropped by DDS; the ROS default is 10) (10 … 100000)
