#!/usr/bin/env bash
# The 600 s drive cycle, optimised against baseline, and its plots for the README:
#   bash scripts/run_trace.sh [--out runs/drive_cycle] [more engine options, e.g. --windows 4000]
# Runs the main job on ctamd_bringup/config/traces/drive_cycle_600s.csv with --compare
# (two runs: nelder_mead, then baseline), then copies the energy/power plots and the band
# tables to docs/img/ (drive_cycle_*.png) and prints the tables.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=runs/drive_cycle
ARGS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --out) OUT="$2"; shift 2 ;;
    *) ARGS+=("$1"); shift ;;
  esac
done
TRACE=ros_ws/src/ctamd_bringup/config/traces/drive_cycle_600s.csv
start=$(date +%s)
bash scripts/run_engine.sh --trace "$TRACE" --compare --out "$OUT" "${ARGS[@]}"
echo "[run_trace] wall time $(( $(date +%s) - start )) s (both runs and the analysis)"
mkdir -p docs/img
cp "$OUT/compare/compare_energy_vs_time.png" docs/img/drive_cycle_energy_vs_time.png
cp "$OUT/nelder_mead/analysis/windows.png" docs/img/drive_cycle_windows.png 2>/dev/null || true
for m in nelder_mead baseline; do
  echo "== $m: $OUT/$m/analysis/bands.csv"; column -s, -t < "$OUT/$m/analysis/bands.csv"
  du -sh "$OUT/$m/bag"
done
echo "== optimised (A) vs baseline (B): $OUT/compare/compare_bands.csv"; column -s, -t < "$OUT/compare/compare_bands.csv"
