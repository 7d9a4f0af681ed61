#!/usr/bin/env bash
# The main job: set up (idempotent), then run the whole suite — 16 valves over
# an engine-speed sweep on optimised trajectories — record a bag, analyse it.
#   bash scripts/run_engine.sh                    # default 1500 -> 6000 rpm sweep
#   bash scripts/run_engine.sh --compare          # also a baseline run, compared
#   bash scripts/run_engine.sh --profile "1500:0.2,6000~0.3,6000:0.1" --topology single_switch
# All options: bash scripts/run_engine.sh --help
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# shellcheck disable=SC1091
source scripts/env.sh
# env.sh confined DDS to this machine (the loopback profile); node logs, ROS_LOG_DIR
# included, go to the run folder (<out>/<method>/logs).
# A domain of our own unless the caller chose one (two runs in one domain cross-talk):
# a free one (no bound Fast DDS port, no live lease), leased to this PID, which exec keeps.
if [ -z "${CTAMD_KEEP_DOMAIN:-}" ]; then
  ROS_DOMAIN_ID="$(python -m ctamd_testing.domain --owner $$)"
  export ROS_DOMAIN_ID
fi
exec ros_ws/install/ctamd_bringup/lib/ctamd_bringup/engine "$@"
