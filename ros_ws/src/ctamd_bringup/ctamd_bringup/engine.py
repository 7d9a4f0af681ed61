"""``ros2 run ctamd_bringup engine``: the main job.

Runs the whole suite (recorder, planner, sim, driver, speed profile; with
``--composed`` the composed engine in place of sim and driver) under the
process supervisor with one engine YAML, records a bag, analyses it, and
prints where the bag, CSV and plots are.  ``--compare`` runs the baseline
trajectory too and compares the two runs.  Ctrl-C, SIGTERM or SIGHUP, once or
repeatedly, stops every node in order (the recorder last, so the bag closes
cleanly), keeps the bag and exits with 128 + the signal.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import time
from datetime import datetime
from pathlib import Path

from ctamd_model import TOPOLOGIES
from ctamd_runtime.network import isolate
from ctamd_testing.process import ros_env

from .profile import ProfileError, SpeedProfile
from .suite import METHODS, default_params_file, stop_order, suite_nodes, write_run_params
from .supervisor import Interrupted, StopSignals, Supervisor

DEFAULT_PROFILE = '1500:0.16,3000:0.08,6000~0.1,6000:0.1'


def _progress(log: Path, seen: int, echo) -> int:
    """Echo the speed-profile node's new progress lines; returns lines seen."""
    if not log.exists():
        return seen
    lines = log.read_text(errors='replace').splitlines()
    for line in lines[seen:]:
        m = re.search(r'\]:? (t=.*|playing .*|profile finished.*)$', line)
        if m:
            echo(f'[engine] {m.group(1)}')
    return len(lines)


def run_once(run_dir: Path, *, profile: str, method: str, topology: str | None, params: Path,
             timeout: float, echo=print, signals: StopSignals | None = None,
             composed: bool = False) -> tuple[str, Path]:
    """One supervised run; returns (outcome, bag path).

    ``signals``: the main job's StopSignals (a stop signal during the run ends it as
    'interrupted'; none interrupts the stop of the nodes).  ``composed``: the composed
    engine in place of the sim and the driver (suite_nodes).
    """
    signals = signals or StopSignals()
    run_dir.mkdir(parents=True, exist_ok=True)
    run_params = write_run_params(params, run_dir / 'engine.yaml', method=method, topology=topology,
                                  initial_rpm=SpeedProfile.load(profile).speed(0.0))
    bag = run_dir / 'bag'
    nodes = suite_nodes(profile=profile, bag_path=bag, composed=composed)
    sup = Supervisor(nodes, run_params, log_dir=run_dir / 'logs', env=ros_env(), echo=echo)
    outcome = 'interrupted'
    t0 = time.monotonic()
    try:
        try:
            sup.start(progress=r'presolve|planner ready')
        except (RuntimeError, TimeoutError) as e:
            echo(f'[engine] {e}')
            return 'failed:start', bag
        seen = 0
        deadline = t0 + timeout
        while True:
            outcome = sup.wait(until_exit='speed_profile', timeout=2.0)
            seen = _progress(run_dir / 'logs' / 'speed_profile.log', seen, echo)
            if outcome != 'timeout':
                break
            if time.monotonic() > deadline:
                echo(f'[engine] run exceeded {timeout:.0f} s wall time; stopping')
                break
    except KeyboardInterrupt as e:
        echo(f'\n[engine] {_what(e)}: stopping the suite (the bag is kept)')
        outcome = 'interrupted'
    finally:
        with signals.shielded():
            sup.stop(stop_order(nodes))
    if signals.first is not None:          # (also when it came during the stop)
        outcome = 'interrupted'
    echo(f'[engine] run {outcome} after {time.monotonic() - t0:.1f} s wall; bag: {bag}')
    return outcome, bag


def _what(e: BaseException) -> str:
    return 'Ctrl-C' if not isinstance(e, Interrupted) or e.signum == signal.SIGINT else str(e)


def main(argv=None):
    ap = argparse.ArgumentParser(prog='engine', description=__doc__.split('\n')[0])
    ap.add_argument('--profile', default=DEFAULT_PROFILE,
                    help='speed profile: YAML file or "RPM:S,RPM~S,..." in simulated seconds '
                         f'(default {DEFAULT_PROFILE})')
    ap.add_argument('--method', choices=METHODS, default='nelder_mead', help='trajectory kind')
    ap.add_argument('--compare', action='store_true', help='also run the baseline and compare')
    ap.add_argument('--topology', choices=TOPOLOGIES, help='drive topology (default: the YAML)')
    ap.add_argument('--params', type=Path, help='engine YAML (default: ctamd_bringup/config/engine.yaml)')
    ap.add_argument('--out', type=Path, help='run folder (default: runs/<date-time>)')
    ap.add_argument('--timeout', type=float, default=1200.0, help='wall-time limit per run, s')
    ap.add_argument('--composed', action='store_true',
                    help='run the driver and the sim as one composed engine (one process, one loop, as fast '
                         'as the machine allows) instead of the lock-step pair')
    a = ap.parse_args(argv)
    try:
        SpeedProfile.load(a.profile)
    except ProfileError as e:
        ap.error(str(e))
    params = a.params or default_params_file()
    if not Path(params).exists():
        ap.error(f'no such parameter file: {params}')
    out = a.out or Path('runs') / datetime.now().strftime('%Y%m%d_%H%M%S')
    isolate(os.environ)
    with StopSignals() as signals:
        try:
            return _main(a, params, out, signals)
        except KeyboardInterrupt as e:          # between the runs' supervised parts: no node runs
            print(f'\n[engine] {_what(e)}: stopped', flush=True)
            return signals.exit_code or 130


def _main(a, params, out: Path, signals: StopSignals) -> int:
    t0 = time.monotonic()
    methods = [a.method] + (['baseline'] if a.compare and a.method != 'baseline' else [])
    bags = []
    for method in methods:
        print(f'[engine] === {method} run: profile {a.profile} ===', flush=True)
        outcome, bag = run_once(out / method, profile=a.profile, method=method, topology=a.topology,
                                params=Path(params), timeout=a.timeout, signals=signals, composed=a.composed)
        if outcome == 'interrupted':
            print(f'[engine] interrupted; the bag so far is readable: {bag}')
            return signals.exit_code or 130
        if outcome != 'done':
            print(f'[engine] run failed ({outcome}); logs in {out / method / "logs"}', file=sys.stderr)
            return 1
        bags.append(bag)
    try:
        from .analyze import analyse, compare
        results = [analyse(bag, bag.parent / 'analysis') for bag in bags]
        if len(results) == 2:
            compare(*results, out / 'compare')
    except KeyboardInterrupt as e:
        print(f'\n[engine] {_what(e)} during the analysis: analysis stopped (the runs are complete; '
              f'analyse them later with `ros2 run ctamd_bringup analyze BAG`): '
              + ', '.join(str(b) for b in bags), flush=True)
        return signals.exit_code or 130
    print(f'\n[engine] done in {time.monotonic() - t0:.0f} s wall. Run folder: {out}')
    for bag in bags:
        print(f'  bag: {bag}\n  csv/plots: {bag.parent / "analysis"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
