# speed_profile parameters: every key with its default and what it means.
# GENERATED from ctamd_bringup.parameters:SPEED_PROFILE by `python -m ctamd_runtime.gen_params`: edit the schema, not this file.
#   ros2 run ctamd_bringup speed_profile --ros-args --params-file config/speed_profile.yaml
# use_sim_time, control_rate_hz, model_file and model.* are the suite-wide keys: the engine YAML
# (ctamd_bringup/config/engine.yaml) sets them once for every node in its /** section.
# Read-only keys are read once at start-up; (live) keys can be changed with ros2 param set.
speed_profile:
  ros__parameters:
    use_sim_time: true        # follow /clock (true by default: this node runs in the suite's simulated time; false runs it on wall time)
    control_rate_hz: 20000.0  # control (lock-step) rate of the suite [Hz] (1.0 … 1000000.0)
    model_file: ''            # engine model: a ctamd_model YAML or a ROS params file with a /** `model` section ('' = ctamd_model's config/actuator.yaml)
    # model.*: 20 optional keys, unset by default (listed in the README table)
    profile: '3000:0.1'       # YAML file, or "RPM:S" holds and "RPM~S" ramps, comma-separated (simulated s; speeds in (0, 20000] rpm)
    trace_file: ''            # drive-cycle trace: CSV of time_s,speed_rpm rows, linear between rows (non-empty: played instead of `profile`)
    period_s: 0.001           # simulated time between commands [s] (1.0e-06 … 10.0)
    hold_after_s: 0.0         # simulated time to keep the last speed after the profile [s] (0.0 … 1000000.0)
