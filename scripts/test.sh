#!/usr/bin/env bash
# scripts/test.sh — THE test command of the CTAMD suite:   bash scripts/test.sh
#
# Runs scripts/setup.sh (fast when nothing changed), sources scripts/env.sh,
# gives the run its own ROS_DOMAIN_ID (a free one in 1..101 unless
# ROS_DOMAIN_ID is already set), keeps DDS discovery on this machine, then runs
# pytest over tests/ and ros_ws/src/*/test.
#
#   bash scripts/test.sh                      everything
#   bash scripts/test.sh -k planner -x        extra pytest arguments
#   bash scripts/test.sh tests/test_foo.py    only these paths
#
# Knobs: CTAMD_TEST_TIMEOUT (per-test timeout in s, default 600),
#        CTAMD_SKIP_SETUP=1 (do not run setup.sh first).
# Exits non-zero when pytest fails or collects no tests (pytest's exit 5).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
log() { printf '[test] %s\n' "$*"; }

if [ "${CTAMD_SKIP_SETUP:-0}" != 1 ]; then
  bash "$ROOT/scripts/setup.sh"
fi

# Decide the domain before env.sh applies its interactive default.
USER_DOMAIN="${ROS_DOMAIN_ID:-}"

# shellcheck disable=SC1091
source "$ROOT/scripts/env.sh"

# domain_busy D — true if a UDP socket is bound in Fast DDS's port range for
# domain D (7400 + 250*D ... +249), i.e. some participant already lives there.
domain_busy() {
  local lo=$((7400 + 250 * $1)) hi=$((7400 + 250 * $1 + 249))
  awk -v lo="$lo" -v hi="$hi" '
    function hex(s,   i, v) { v = 0; s = toupper(s)
      for (i = 1; i <= length(s); i++) v = v * 16 + index("0123456789ABCDEF", substr(s, i, 1)) - 1
      return v }
    FNR > 1 { n = split($2, a, ":"); p = hex(a[n]); if (p >= lo && p <= hi) { found = 1; exit } }
    END { exit !found }' /proc/net/udp /proc/net/udp6 2>/dev/null
}

if [ -n "$USER_DOMAIN" ]; then
  export ROS_DOMAIN_ID="$USER_DOMAIN"
else
  start=$(( ($$ + RANDOM) % 101 ))
  for i in $(seq 0 100); do
    d=$(( (start + i * 37) % 101 + 1 ))
    if ! domain_busy "$d"; then break; fi
  done
  export ROS_DOMAIN_ID="$d"
fi
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export PYTHONDONTWRITEBYTECODE=1
log "ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE RMW_IMPLEMENTATION=$RMW_IMPLEMENTATION ($CTAMD_ROS_ROUTE)"

# Paths: the ones given on the command line, else tests/ + ros_ws/src/*/test.
paths=()
for a in "$@"; do
  case "$a" in -*) ;; *) [ -e "${a%%::*}" ] && paths+=("$a") ;; esac
done
if [ "${#paths[@]}" -eq 0 ]; then
  [ -d tests ] && paths+=(tests)
  for t in ros_ws/src/*/test; do [ -d "$t" ] && paths+=("$t"); done
  if [ "${#paths[@]}" -eq 0 ]; then
    log "ERROR: no test folders (tests/ or ros_ws/src/*/test) found"
    exit 1
  fi
  set -- "$@" "${paths[@]}"
fi

log "python -m pytest $*"
set +e
# --import-mode=importlib: test files of different packages may share a base
# name (test_node.py, ...); the packages themselves come from PYTHONPATH
# (ros_ws/install, set by env.sh), not from the source tree.
python -m pytest -p no:cacheprovider --rootdir "$ROOT" --import-mode=importlib \
  --timeout "${CTAMD_TEST_TIMEOUT:-600}" -ra "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
  log "ERROR: pytest collected no tests"
  exit 1
fi
exit "$rc"
