"""``ros2 run ctamd_bringup analyze BAG [BAG_B]``: tables, CSV and plots of a run.

Prints the per-event table (the driver's reports, each checked against the
plant trace), the per-speed summary with energy per engine cycle and mean
power per valve and per engine, and writes ``events.csv``, ``summary.csv``
and PNG plots next to the bag (or to ``--out``).  With two bags it also
compares them (e.g. optimised against baseline).

A drive-cycle run also gets the valve train's electrical energy and mean power
per speed band (``bands.csv``; :data:`ctamd_bringup.analysis.BAND_EDGES`) and
plots of energy and power against time; a windowed bag (full-rate traces only
in windows) is cross-checked in its windows, the largest differences printed.
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from ctamd_model import load_suite

from . import plots
from .analysis import (band_energy, cross_check, event_rows, full_rate_segments, load_run, match_events,
                       recompute_events, summary)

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


BAND_COLUMNS = ('band', 'time_s', 'events', 'supply_energy_J', 'ohmic_loss_J', 'mean_power_W', 'mean_ohmic_power_W')
MAX_PRINTED_EVENTS = 64      # a longer run's events are in events.csv only


def format_bands(rows) -> str:
    lines = [f'{"band [rpm]":<18} {"time":>8} {"events":>7} {"E_supply":>10} {"E_ohmic":>9} {"P_mean":>8} '
             f'{"P_ohmic":>8}\n{"":<18} {"[s]":>8} {"":>7} {"[J]":>10} {"[J]":>9} {"[W]":>8} {"[W]":>8}']
    for r in rows:
        lines.append(f'{r["band"]:<18} {r["time_s"]:8.2f} {r["events"]:7d} {r["supply_energy_J"]:10.3f} '
                     f'{r["ohmic_loss_J"]:9.3f} {r["mean_power_W"]:8.2f} {r["mean_ohmic_power_W"]:8.2f}')
    return '\n'.join(lines)


def analyse(bag: Path, out: Path, params=None, echo=print, until: float | None = None) -> dict:
    """Analyse one bag; returns the run, events, checks, summary and band rows.

    ``until``: the energy table and plots end this long (s) after the profile began (its first
    engine command; the sim's clock starts a little earlier): a trace's end, not the steps the
    sim ran while the main job stopped it.
    """
    run = load_run(bag, params)
    if until is not None:
        start = run.profile_start if run.profile_start == run.profile_start else 0.0
        run = cut_run(run, start + until)
    measured = recompute_events(run)
    events = run.reported or measured
    pairs = match_events(run.reported, measured)
    rows = summary(events, len(run.valves))
    bands = band_energy(events, run.engine_t, run.speed)
    windows = full_rate_segments(run.t)
    windowed = len(windows) > 1
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / 'events.csv', event_rows(events), EVENT_COLUMNS)
    write_csv(out / 'summary.csv', rows, SUMMARY_COLUMNS)
    write_csv(out / 'bands.csv', bands, BAND_COLUMNS)
    echo(f'\n== {bag} ==')
    echo('messages: ' + ', '.join(f'{t} {n}' for t, n in sorted(run.counts.items())))
    shown = events if len(events) <= MAX_PRINTED_EVENTS else events[:MAX_PRINTED_EVENTS]
    echo(f'\nper-event table ({len(events)} events, source: '
         f'{"driver reports" if run.reported else "plant trace"}'
         + (f'; the first {len(shown)}, all in events.csv' if len(shown) < len(events) else '') + '):')
    echo(EVENT_HEADER)
    for e in shown:
        echo(_fmt_event(e))
    check = cross_check(pairs)
    if run.reported:
        where = (f'{len(windows)} full-rate windows ({sum(w.stop - w.start for w in windows)} samples)'
                 if windowed else 'the plant trace')
        echo(f'\ndriver reports vs {where}: {len(pairs)} of {len(run.reported)} reports matched '
             f'{len(measured)} measured transitions; max differences: 5-95 % {1e6 * check["t_5_95_s"]:.1f} us, '
             f'landing {check["landing_velocity_m_s"]:.4f} m/s, ohmic loss {1e3 * check["ohmic_loss_J"]:.4f} mJ '
             f'({100 * check["ohmic_loss_rel"]:.2f} %), supply energy {1e3 * check["supply_energy_J"]:.4f} mJ')
    echo('\nper-speed summary (energy per engine cycle: one opening + one closing per valve):')
    echo(format_summary(rows))
    echo(f'\nvalve-train electrical energy per speed band ({len(run.valves)} valves; E_supply drawn from the '
         'supply by the drive, P_mean = E_supply / time in the band):')
    echo(format_bands(bands))
    written = [plots.plot_energy_vs_time({run_label(run.path): (run, events)}, out / 'energy_vs_time.png'),
               plots.plot_energy_vs_speed({run_label(run.path): rows}, out / 'energy_vs_speed.png')]
    if windowed:
        written.append(plots.plot_windows(run, out / 'windows.png'))
    elif len(run.t):
        speeds = [r['speed_rpm'] for r in rows]
        picks = sorted({speeds[0], speeds[-1]}) if speeds else []
        written += [plots.plot_lift_vs_crank(run, out / 'lift_vs_crank.png', picks),
                    plots.plot_traces(run, out / 'traces.png', 0, picks[-1] if picks else None)]
    echo(f'\nwrote {out / "events.csv"}, {out / "summary.csv"}, {out / "bands.csv"}\nplots: '
         + ', '.join(str(p) for p in written))
    return {'run': run, 'events': events, 'measured': measured, 'pairs': pairs, 'summary': rows,
            'bands': bands, 'cross_check': check, 'windowed': windowed}


def cut_run(run, until: float):
    """The run up to engine time ``until`` (s): samples, engine states and events that start before it."""
    import dataclasses
    k = run.t <= until
    e = run.engine_t <= until
    return dataclasses.replace(
        run, t=run.t[k], lift=run.lift[k], current=run.current[k], voltage=run.voltage[k], seated=run.seated[k],
        at_stop=run.at_stop[k], impact_v=run.impact_v[k], impacts=run.impacts[k], engine_t=run.engine_t[e],
        speed=run.speed[e], crank=run.crank[e], reported=[ev for ev in run.reported if ev.t_start < until])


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
    rows = compare_bands(a['bands'], b['bands'])
    echo(f'\nvalve-train electrical energy per speed band, {la} (A) vs {lb} (B):')
    echo(f'{"band [rpm]":<18} {"E A [J]":>9} {"E B [J]":>9} {"A/B":>6} {"P A [W]":>8} {"P B [W]":>8}')
    for r in rows:
        echo(f'{r["band"]:<18} {r["energy_a_J"]:9.3f} {r["energy_b_J"]:9.3f} {r["a_over_b"]:6.3f} '
             f'{r["power_a_W"]:8.2f} {r["power_b_W"]:8.2f}')
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / 'compare_bands.csv', rows, COMPARE_BAND_COLUMNS)
    written = [plots.plot_energy_vs_speed({la: a['summary'], lb: b['summary']}, out / 'compare_energy_vs_speed.png'),
               plots.plot_energy_vs_time({la: (a['run'], a['events']), lb: (b['run'], b['events'])},
                                         out / 'compare_energy_vs_time.png')]
    if not (a.get('windowed') or b.get('windowed')) and len(a['run'].t) and len(b['run'].t):
        top = max((r['speed_rpm'] for r in a['summary']), default=None)
        written.append(plots.plot_transition_compare({la: a['run'], lb: b['run']}, out / 'compare_transition.png',
                                                     0, top))
    echo(f'wrote {out / "compare_bands.csv"}\nplots: ' + ', '.join(str(p) for p in written))
    return rows


COMPARE_BAND_COLUMNS = ('band', 'energy_a_J', 'energy_b_J', 'a_over_b', 'power_a_W', 'power_b_W')


def compare_bands(a_rows, b_rows) -> list[dict]:
    """Band by band (and the total): run A's energy and mean power against run B's."""
    by_band = {r['band']: r for r in b_rows}
    out = []
    for r in a_rows:
        s = by_band.get(r['band'])
        if s is None:
            continue
        ea, eb = r['supply_energy_J'], s['supply_energy_J']
        out.append({'band': r['band'], 'energy_a_J': ea, 'energy_b_J': eb,
                    'a_over_b': ea / eb if eb else float('nan'),
                    'power_a_W': r['mean_power_W'], 'power_b_W': s['mean_power_W']})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog='analyze', description=__doc__.split('\n')[0])
    ap.add_argument('bags', nargs='+', type=Path, help='one bag, or two to compare')
    ap.add_argument('--out', type=Path, help='output folder (default: <bag>/analysis)')
    ap.add_argument('--params', type=Path, help='model YAML (default: the one stored in the bag)')
    ap.add_argument('--until', type=float,
                    help="analyse up to this long after the profile began, s (e.g. the trace's duration)")
    a = ap.parse_args(argv)
    if len(a.bags) > 2:
        ap.error('give one bag, or two to compare')
    try:
        params = load_suite(str(a.params)) if a.params else None
        results = []
        for i, bag in enumerate(a.bags, 1):
            out = (a.out / f'{i}_{run_label(bag)}') if (a.out and len(a.bags) > 1) else (a.out or bag / 'analysis')
            results.append(analyse(bag, out, params, until=a.until))
        if len(results) == 2:
            compare(*results, a.out or a.bags[0] / 'analysis')
    except (FileNotFoundError, ValueError) as e:
        print(f'analyze: {e}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
