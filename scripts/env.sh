# shellcheck shell=bash
# scripts/env.sh — source me (from any directory):   source scripts/env.sh
#
# Sets up a shell to run and test the CTAMD suite:
#   * ROS 2 Jazzy: the repo's .venv (PyPI ros-jazzy-* wheels, made by
#     scripts/setup.sh), or a real /opt/ros/jazzy when there is no .venv or
#     CTAMD_ROS_ROUTE=system is set;
#   * AMENT_PREFIX_PATH / CMAKE_PREFIX_PATH include the venv prefix (the wheels
#     put share/ament_index there and nothing else sets it);
#   * ros_ws/install/setup.bash (PYTHONPATH, LD_LIBRARY_PATH of the generated
#     interface libraries, AMENT_PREFIX_PATH of the workspace packages);
#   * RMW_IMPLEMENTATION=rmw_fastrtps_cpp and DDS confined to this machine: the
#     Fast DDS loopback profile (FASTRTPS_DEFAULT_PROFILES_FILE, UDP on 127.0.0.1
#     + shared memory) with ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (LOCALHOST
#     with the profile reopens 0.0.0.0; see ctamd_runtime/network.py). Left alone
#     under CTAMD_ALLOW_NETWORK=1. ROS_DOMAIN_ID is left as it is
#     (unset, a node uses domain 0; scripts/test.sh and run_engine.sh pick a
#     free domain of their own unless it is set).
# Safe under `set -u`/`set -e` callers; returns non-zero if nothing was found.

_ctamd_had_u=0
case $- in *u*) _ctamd_had_u=1; set +u ;; esac

_ctamd_src=""
if [ -n "${BASH_SOURCE[0]:-}" ]; then
  _ctamd_src="${BASH_SOURCE[0]}"
elif [ -n "${ZSH_VERSION:-}" ]; then
  eval '_ctamd_src="${(%):-%x}"'
fi
CTAMD_ROOT="$(cd "$(dirname "${_ctamd_src:-.}")/.." && pwd)"
export CTAMD_ROOT

# _ctamd_prepend VAR DIR — prepend DIR to a colon list once.
_ctamd_prepend() {
  local cur
  eval "cur=\"\${$1:-}\""
  case ":$cur:" in
    *":$2:"*) ;;
    *) if [ -n "$cur" ]; then eval "export $1=\"\$2:\$cur\""; else eval "export $1=\"\$2\""; fi ;;
  esac
}

_ctamd_rc=0
if [ "${CTAMD_ROS_ROUTE:-}" = system ] ||
   { [ ! -x "$CTAMD_ROOT/.venv/bin/python" ] && [ -f /opt/ros/jazzy/setup.bash ]; }; then
  # Route B: a real ROS 2 Jazzy install (apt). Build ros_ws with its colcon.
  # shellcheck disable=SC1091
  . /opt/ros/jazzy/setup.bash
  export CTAMD_ROS_ROUTE=system
  : "${RMW_IMPLEMENTATION:=rmw_fastrtps_cpp}"
  export RMW_IMPLEMENTATION
elif [ -x "$CTAMD_ROOT/.venv/bin/python" ]; then
  # Route A (default): the venv made by scripts/setup.sh.
  # shellcheck disable=SC1091
  . "$CTAMD_ROOT/.venv/bin/activate"
  export CTAMD_ROS_ROUTE=venv
  _ctamd_prepend AMENT_PREFIX_PATH "$CTAMD_ROOT/.venv"
  _ctamd_prepend CMAKE_PREFIX_PATH "$CTAMD_ROOT/.venv"
  # The venv only has Fast DDS.
  export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
else
  echo "[env] no .venv in $CTAMD_ROOT and no /opt/ros/jazzy: run  bash scripts/setup.sh" >&2
  _ctamd_rc=1
fi

if [ "$_ctamd_rc" = 0 ]; then
  if [ -f "$CTAMD_ROOT/ros_ws/install/setup.bash" ]; then
    if [ -n "${ZSH_VERSION:-}" ] && [ -f "$CTAMD_ROOT/ros_ws/install/setup.zsh" ]; then
      # shellcheck disable=SC1091
      . "$CTAMD_ROOT/ros_ws/install/setup.zsh"
    else
      # shellcheck disable=SC1091
      . "$CTAMD_ROOT/ros_ws/install/setup.bash"
    fi
  else
    echo "[env] ros_ws is not built yet (run bash scripts/setup.sh); only the base ROS packages are available" >&2
  fi
  if [ "${CTAMD_ALLOW_NETWORK:-}" != 1 ]; then
    _ctamd_profile="$CTAMD_ROOT/ros_ws/install/ctamd_runtime/share/ctamd_runtime/config/fastdds_loopback.xml"
    [ -f "$_ctamd_profile" ] || _ctamd_profile="$CTAMD_ROOT/ros_ws/src/ctamd_runtime/config/fastdds_loopback.xml"
    export FASTRTPS_DEFAULT_PROFILES_FILE="$_ctamd_profile"
    export ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT
    unset ROS_LOCALHOST_ONLY _ctamd_profile
  fi
fi

unset -f _ctamd_prepend
unset _ctamd_src
if [ "$_ctamd_had_u" = 1 ]; then set -u; fi
unset _ctamd_had_u
# shellcheck disable=SC2317
return "$_ctamd_rc" 2>/dev/null || { _r=$_ctamd_rc; unset _ctamd_rc; exit "$_r"; }
