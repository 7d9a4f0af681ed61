"""``ros2 run ctamd_bringup analyze BAG [BAG_B]``: tables, CSV and plots of a run.

Prints the per-event table (the driver's reports, each checked against the
plant trace), the per-speed summary with energy per engine cycle and mean
power per valve and per engine, and writes ``events.csv``, ``summary.csv``
and PNG plots next to the bag (or to ``--out``).  With two bags it also
compares them (e.g. optimised against baseline).
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from ctamd_model import load_suite

from . import plots
from .analysis import event_rows, load_run, match_events, recompute_events, summary

EVENT_COLUMNS = ('valve', 'direction', 'speed_rpm', 't_5_95', 't_5_95_limit', 'landing_velocity',
                 'ohmic_loss', 'planned_ohmic_loss', 'supply_energy', 'tracking_error', 't_ok', 'landing_ok')


def _fmt_event(e) -> str:
    ok = lambda b: 'pass' if b else 'FAIL'  # noqa: E731
    return (f'{e.valve:<18} {e.direction:<5} {e.speed_rpm:6.0f} {1e3 * e.t_5_95:6.3f} {1e3 * e.t_5_95_limit:6.3f} '
            f'{e.landing_velocity:6.3f} {1e3 * e.ohmic_loss:8.2f} {1e3 * e.planned_ohmic_loss:8.2f} '
            f'{1e6 * e.tracking_error:7.1f}  {ok(e.t_ok):4} {ok(e.landing_ok):4}')


EVENT_HEADER = (f'{"valve":<18} {"dir":<5} {"rpm":>6} {"t5-95":>6} {"limit":>6} {"v_land":>6} '
                f'{"E_ohm":>8} {"E_plan":>8} {"err":>7}  {"t":4} {"land":4}\n'
                f'{"":<18} {"":<5} {"":>6} {"[ms]":>6} {"[ms]":>6} {"[m/s]":>6} {"[mJ]":>8} {"[mJ]":>8} {"[um]":>7}')

SUMMARY_COLUMNS = ('speed_rpm', 'events', 'passed', 't_5_95_max_ms', 't_5_95_limit_ms', 'landing_max_m_s',
                   'ohmic_open_mJ', 'ohmic_close_mJ', 'energy_per_valve_cycle_mJ', 'supply_per_valve_cycle_mJ',
                   'power_per_valve_W', 'power_engine_W')


def format_summary(rows) -> str:
    head = (f'{"rpm":>6} {"events":>6} {"pass":>5} {"t5-95max":>9} {"limit":>6} {"v_land":>6} {"E_open":>7} '
            f'{"E_close":>7} {"E/valve/cyc":>11} {"P/valve":>8} {"P/engine":>9}\n'
            f'{"":>6} {"":>6} {"":>5} {"[ms]":>9} {"[ms]":>6} {"[m/s]":>6} {"[mJ]":>7} {"[mJ]":>7} {"[mJ]":>11} '
            f'{"[W]":>8} {"[W]":>9}')
    lines = [head]
    for r in rows:
        lines.append(f'{r["speed_rpm"]:6.0f} {r["events"]:6d} {r["passed"]:5d} {r["t_5_95_max_ms"]:9.3f} '
                     f'{r["t_5_95_limit_ms"]:6.3f} {r["landing_max_m_s"]:6.3f} {r["ohmic_open_mJ"]:7.2f} '
                     f'{r["ohmic_close_mJ"]:7.2f} {r["energy_per_valve_cycle_mJ"]:11.2f} '
                     f'{r["power_per_valve_W"]:8.3f} {r["power_engine_W"]:9.2f}')
    return '\n'.join(lines)


def write_csv(path: Path, rows, columns):
    with open(path, 'w', newline='') as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction='ignore')
        w.writeheader()
        w.writerows(rows)


def analyse(bag: Path, out: Path, params=None, echo=print) -> dict:
    """Analyse one bag; returns the run, events, checks and summary rows."""
    run = load_run(bag, params)
    measured = recompute_events(run)
    events = run.reported or measured
    pairs = match_events(run.reported, measured)
    rows = summary(events, len(run.valves))
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / 'events.csv', event_rows(events), EVENT_COLUMNS)
    write_csv(out / 'summary.csv', rows, SUMMARY_COLUMNS)
    echo(f'\n== {bag} ==')
    echo('messages: ' + ', '.join(f'{t} {n}' for t, n in sorted(run.counts.items())))
    echo(f'\nper-event table ({len(events)} events, source: '
         f'{"driver reports" if run.reported else "plant trace"}):')
    echo(EVENT_HEADER)
    for e in events:
        echo(_fmt_event(e))
    if run.reported:
        worst_t = max((abs(r.t_5_95 - m.t_5_95) for r, m in pairs), default=float('nan'))
        worst_v = max((abs(r.landing_velocity - m.landing_velocity) for r, m in pairs), default=float('nan'))
        worst_e = max((abs(r.ohmic_loss - m.ohmic_loss) / max(m.ohmic_loss, 1e-9) for r, m in pairs),
                      default=float('nan'))
        echo(f'\ndriver reports vs plant trace: {len(pairs)} of {len(run.reported)} reports matched '
             f'{len(measured)} measured transitions; worst differences: 5-95 % {1e6 * worst_t:.1f} us, '
             f'landing {worst_v:.4f} m/s, ohmic loss {100 * worst_e:.2f} %')
    echo('\nper-speed summary (energy per engine cycle: one opening + one closing per valve):')
    echo(format_summary(rows))
    speeds = [r['speed_rpm'] for r in rows]
    picks = sorted({speeds[0], speeds[-1]}) if speeds else []
    written = [plots.plot_lift_vs_crank(run, out / 'lift_vs_crank.png', picks),
               plots.plot_traces(run, out / 'traces.png', 0, picks[-1] if picks else None),
               plots.plot_energy_vs_speed({run_label(run.path): rows}, out / 'energy_vs_speed.png')]
    echo(f'\nwrote {out / "events.csv"}, {out / "summary.csv"}\nplots: ' + ', '.join(str(p) for p in written))
    return {'run': run, 'events': events, 'measured': measured, 'pairs': pairs, 'summary': rows}


def run_label(bag: Path) -> str:
    """A run's name: the bag folder, or its parent when the folder is just 'bag' (the main job's)."""
    bag = Path(bag)
    return bag.parent.name if bag.name == 'bag' else bag.name


def compare(a: dict, b: dict, out: Path, echo=print):
    la, lb = run_label(a['run'].path), run_label(b['run'].path)
    if la == lb:
        la, lb = f'A:{la}', f'B:{lb}'
    echo(f'\n== comparison: {la} vs {lb} ==')
    echo(f'{"rpm":>6} {"E/valve/cyc A":>14} {"B":>8} {"B/A":>6} {"P/engine A":>11} {"B":>8}  [mJ, W]')
    rb = {r['speed_rpm']: r for r in b['summary']}
    for r in a['summary']:
        s = rb.get(r['speed_rpm'])
        if s:
            ratio = s['energy_per_valve_cycle_mJ'] / r['energy_per_valve_cycle_mJ'] if r['energy_per_valve_cycle_mJ'] else np.nan
            echo(f'{r["speed_rpm"]:6.0f} {r["energy_per_valve_cycle_mJ"]:14.2f} {s["energy_per_valve_cycle_mJ"]:8.2f} '
                 f'{ratio:6.2f} {r["power_engine_W"]:11.2f} {s["power_engine_W"]:8.2f}')
    top = max((r['speed_rpm'] for r in a['summary']), default=None)
    p1 = plots.plot_energy_vs_speed({la: a['summary'], lb: b['summary']}, out / 'compare_energy_vs_speed.png')
    p2 = plots.plot_transition_compare({la: a['run'], lb: b['run']}, out / 'compare_transition.png', 0, top)
    echo(f'plots: {p1}, {p2}')


def main(argv=None):
    ap = argparse.ArgumentParser(prog='analyze', description=__doc__.split('\n')[0])
    ap.add_argument('bags', nargs='+', type=Path, help='one bag, or two to compare')
    ap.add_argument('--out', type=Path, help='output folder (default: <bag>/analysis)')
    ap.add_argument('--params', type=Path, help='model YAML (default: the one stored in the bag)')
    a = ap.parse_args(argv)
    if len(a.bags) > 2:
        ap.error('give one bag, or two to compare')
    try:
        params = load_suite(str(a.params)) if a.params else None
        results = []
        for i, bag in enumerate(a.bags, 1):
            out = (a.out / f'{i}_{run_label(bag)}') if (a.out and len(a.bags) > 1) else (a.out or bag / 'analysis')
            results.append(analyse(bag, out, params))
        if len(results) == 2:
            compare(*results, a.out or a.bags[0] / 'analysis')
    except (FileNotFoundError, ValueError) as e:
        print(f'analyze: {e}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
