#!/usr/bin/env python3
"""Closed-loop loss at held speeds off the plan map's nodes against the exact plan there.

Runs the main job (scripts/run_engine.sh) over a profile of holds, then, per
held speed, compares the measured closed-loop ohmic loss per transition (the
bag analysis's events.csv, the later half of the events at each held speed, when the
driver runs on the plan for that speed) with the loss of the exact plan at that
speed: a full-budget Nelder–Mead solve of the same problem by the planner core,
with no cache.  Prints a table; writes it as CSV next to the run.

    python scripts/bench_held_speeds.py                       # 1375 2625 3875 5125 6375 rpm
    python scripts/bench_held_speeds.py --speeds 1125,4625 --hold 0.2 --out runs/held
    python scripts/bench_held_speeds.py --analysis runs/held/nelder_mead/analysis   # no new run
"""
from __future__ import annotations

import argparse
import csv
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_engine(speeds, hold, out: Path) -> Path:
    profile = ','.join(f'{s:g}:{hold:g}' for s in speeds)
    cmd = ['bash', str(ROOT / 'scripts/run_engine.sh'), '--profile', profile, '--out', str(out)]
    print('running:', ' '.join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    return out / 'nelder_mead' / 'analysis'


def measured(analysis: Path, speeds) -> dict:
    """rpm → (direction → [closed-loop ohmic loss per transition]) of the events at that held speed
    (within 1 rpm), the later half of them in the run's order (once the driver runs on the plan made
    for that speed: its polish is asked for when the speed arrives)."""
    rows = list(csv.DictReader((analysis / 'events.csv').open()))
    out = {}
    for s in speeds:
        for d in ('open', 'close'):
            at = [float(r['ohmic_loss']) for r in rows
                  if r['direction'] == d and abs(float(r['speed_rpm']) - s) < 1.0]
            out.setdefault(s, {})[d] = at[len(at) // 2:]
    return out


def exact_losses(speeds, max_evaluations: int) -> dict:
    """rpm → direction → the exact plan's ohmic loss (a fresh solve at that speed, no cache)."""
    from ctamd_planner.config import ServiceConfig
    from ctamd_planner.request import PlanRequest
    from ctamd_planner.service import PlannerService
    res = {}
    # a memory-only cache, and no yardstick solves: only the plans' own losses are wanted
    svc = PlannerService(config=ServiceConfig(max_evaluations=max_evaluations, yardstick=False), log=lambda m: None)
    for s in speeds:
        res[s] = {}
        for direction in ('open', 'close'):
            served = svc.plan(PlanRequest(float(s), 'intake', direction))
            res[s][direction] = served.metrics['ohmic_loss']
            print(f'exact plan {direction} @ {s:g} rpm: {1e3 * res[s][direction]:.3f} mJ', flush=True)
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--speeds', default='1375,2625,3875,5125,6375', help='held speeds, rpm (comma-separated)')
    ap.add_argument('--hold', type=float, default=0.2, help='engine time per hold, s')
    ap.add_argument('--out', type=Path, default=ROOT / 'runs' / 'held_speeds')
    ap.add_argument('--analysis', type=Path, help='analysis folder of an earlier run (no new run)')
    ap.add_argument('--max-evaluations', type=int, default=30000, help="budget of the exact solves (the engine YAML's)")
    a = ap.parse_args(argv)
    try:
        speeds = [float(s) for s in a.speeds.split(',')]
    except ValueError:
        print(f'bench_held_speeds: --speeds must be numbers, got {a.speeds!r}', file=sys.stderr)
        return 2
    analysis = a.analysis or run_engine(speeds, a.hold, a.out)
    meas = measured(analysis, speeds)
    exact = exact_losses(speeds, a.max_evaluations)
    rows = []
    print(f"\n{'rpm':>6} {'dir':>5} {'events':>6} {'closed loop mJ':>15} {'exact plan mJ':>14} {'ratio':>7}")
    for s in speeds:
        for d in ('open', 'close'):
            m = meas[s][d]
            cl = statistics.median(m) if m else float('nan')
            ratio = cl / exact[s][d]
            rows.append({'speed_rpm': s, 'direction': d, 'events': len(m), 'closed_loop_mJ': 1e3 * cl,
                         'exact_plan_mJ': 1e3 * exact[s][d], 'ratio': ratio})
            print(f'{s:6.0f} {d:>5} {len(m):6d} {1e3 * cl:15.3f} {1e3 * exact[s][d]:14.3f} {ratio:7.4f}')
    path = analysis / 'held_speeds.csv'
    with path.open('w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    worst = max(abs(r['ratio'] - 1.0) for r in rows if r['events'])
    print(f'\nworst |closed loop / exact − 1| = {100 * worst:.2f} %   (table: {path})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
