#!/usr/bin/env bash
# scripts/test.sh — THE test command of the CTAMD suite:   bash scripts/test.sh
#
# Runs scripts/setup.sh (fast when nothing changed), sources scripts/env.sh,
# gives the run its own ROS_DOMAIN_ID (a free one in 1..101 from
# ctamd_testing.domain unless ROS_DOMAIN_ID is already set), keeps DDS
# discovery on this machine, then runs
# pytest over tests/ and ros_ws/src/*/test.
#
#   bash scripts/test.sh                      everything
#   bash scripts/test.sh -k planner -x        extra pytest arguments
#   bash scripts/test.sh tests/test_foo.py    only these paths
#
# ROS log files (ROS_LOG_DIR) go to this run's temporary folder, not ~/.ros/log.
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

if [ -n "$USER_DOMAIN" ]; then
  export ROS_DOMAIN_ID="$USER_DOMAIN"
else
  # a free domain (no bound Fast DDS port, no live lease), leased to this shell
  ROS_DOMAIN_ID="$(python -m ctamd_testing.domain --owner $$)"
  export ROS_DOMAIN_ID
fi
# env.sh set the network isolation (the Fast DDS loopback profile); every node checks it
export PYTHONDONTWRITEBYTECODE=1
log "ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-} FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-} RMW_IMPLEMENTATION=$RMW_IMPLEMENTATION ($CTAMD_ROS_ROUTE)"

# Suites: the paths given on the command line (one pytest run), else one
# pytest run per test folder: each ros_ws/src/PKG/test, each tests/SUB/ and the
# test files directly in tests/. Separate runs keep the default import mode
# working (a test may `from conftest import helper`; two packages may both
# have test/conftest.py or test/test_node.py) and isolate rclpy state.
suites=()
have_paths=0
for a in "$@"; do
  case "$a" in -*) ;; *) [ -e "${a%%::*}" ] && have_paths=1 ;; esac
done
has_tests() { [ -n "$(find "$@" -name 'test_*.py' -o -name '*_test.py' 2>/dev/null | head -n 1)" ]; }
if [ "$have_paths" = 0 ]; then
  if [ -d tests ]; then
    top=""
    for f in tests/test_*.py tests/*_test.py; do [ -f "$f" ] && top="$top $f"; done
    [ -n "$top" ] && suites+=("${top# }")
    for d in tests/*/; do
      d="${d%/}"
      case "$(basename "$d")" in __pycache__|.*) continue ;; esac
      has_tests "$d" && suites+=("$d")
    done
  fi
  for t in ros_ws/src/*/test; do
    [ -d "$t" ] && has_tests "$t" && suites+=("$t")
  done
  if [ "${#suites[@]}" -eq 0 ]; then
    log "ERROR: no test files in tests/ or ros_ws/src/*/test"
    exit 1
  fi
else
  suites+=("")
fi

results="$(mktemp -d)"
trap 'rm -rf "$results"' EXIT
export ROS_LOG_DIR="$results/ros_log"
failed_suites=()
n=0
for suite in "${suites[@]}"; do
  n=$((n + 1))
  # shellcheck disable=SC2206
  targets=($suite)
  log "[$n/${#suites[@]}] python -m pytest ${targets[*]} $*"
  set +e
  python -m pytest -p no:cacheprovider --rootdir "$ROOT" \
    --timeout "${CTAMD_TEST_TIMEOUT:-600}" -ra --junitxml "$results/$n.xml" \
    "$@" "${targets[@]}"
  rc=$?
  set -e
  if [ "$rc" -ne 0 ] && [ "$rc" -ne 5 ]; then failed_suites+=("${suite:-$*} (exit $rc)"); fi
  if [ "$rc" -eq 5 ]; then log "no tests collected in ${suite:-$*}"; fi
done

# One closing line over all runs: "total: N passed, N failed, N skipped".
summary="$(python - "$results" <<'EOF'
import glob, sys, xml.etree.ElementTree as ET
tot = fail = skip = 0
for path in glob.glob(sys.argv[1] + '/*.xml'):
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError:
        continue
    for ts in ([root] if root.tag == 'testsuite' else root.iter('testsuite')):
        tot += int(ts.get('tests', 0))
        fail += int(ts.get('failures', 0)) + int(ts.get('errors', 0))
        skip += int(ts.get('skipped', 0))
print(tot, tot - fail - skip, fail, skip)
EOF
)"
read -r total passed nfailed skipped <<<"$summary"
for f in "${failed_suites[@]+"${failed_suites[@]}"}"; do log "FAILED: $f"; done
if [ "$total" -eq 0 ]; then
  log "ERROR: pytest collected no tests"
  echo "total: 0 passed, 0 failed"
  exit 1
fi
echo "total: $passed passed, $nfailed failed, $skipped skipped"
if [ "${#failed_suites[@]}" -gt 0 ]; then exit 1; fi
exit 0
