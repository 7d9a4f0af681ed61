# recorder parameters: every key with its default and what it means.
# GENERATED from ctamd_bringup.parameters:RECORDER by `python -m ctamd_runtime.gen_params`: edit the schema, not this file.
#   ros2 run ctamd_bringup recorder --ros-args --params-file config/recorder.yaml
# use_sim_time, control_rate_hz, model_file and model.* are the suite-wide keys: the engine YAML
# (ctamd_bringup/config/engine.yaml) sets them once for every node in its /** section.
# Read-only keys are read once at start-up; (live) keys can be changed with ros2 param set.
recorder:
  ros__parameters:
    use_sim_time: true                      # follow /clock (true by default: this node runs in the suite's simulated time; false runs it on wall time)
    control_rate_hz: 20000.0                # control (lock-step) rate of the suite [Hz] (1.0 … 1000000.0)
    model_file: ''                          # engine model: a ctamd_model YAML or a ROS params file with a /** `model` section ('' = ctamd_model's config/actuator.yaml)
    # model.*: 20 optional keys, unset by default (listed in the README table)
    bag_path: ''                            # bag folder to create ('' = bags/run_<date-time>)
    topics: ['actuator/state', 'actuator/command', 'engine/state', 'engine/command', 'valve_events', 'controller_state', 'planned_trajectory', 'joint_states', '/diagnostics']  # topics to record (relative names resolve in the node namespace; /clock is left out: every message is stamped)
    flush_interval_s: 1.0                   # wall time between flushes to disk [s] (0.001 … 3600.0)
    discovery_period_s: 0.05                # wall time between looks for new publishers [s] (0.001 … 60.0)
    depth: 2000                             # subscription queue depth (keeps bursts lossless) (1 … 1000000)
    windowed: false                         # record window_topics at full rate only in windows, decimated elsewhere (false: every topic at full rate)
    window_topics: ['actuator/state', 'actuator/command', 'controller_state', 'joint_states', 'engine/state', 'planned_trajectory@1.0']  # the topics windowed recording thins out; NAME@S: that topic only decimated, one message per S simulated seconds, windows or not (e.g. 'planned_trajectory@1.0')
    window_every_n_events: 500              # a window around every Nth valve event (0 = none) (0 … 1000000000)
    window_pre_s: 0.005                     # a window starts this long before its valve leaves its contact [s] (0.0 … 10.0)
    window_post_s: 0.005                    # a window ends this long after its valve lands [s] (0.0 … 10.0)
    window_times: ''                        # fixed windows too: comma-separated START-END in simulated s, e.g. '10-10.5,300-301'
    decimate_period_s: 0.01                 # outside windows one message per topic per this simulated time (0 = none) [s] (0.0 … 3600.0)
    window_delay_s: 0.1                     # simulated time a message waits for the events that may window it [s] (0.0001 … 10.0)
