"""``ros2 run ctamd_bringup engine``: the main job.

Runs the whole suite (recorder, planner, sim, driver, speed profile; with
``--composed`` the composed engine in place of sim and driver) under the
process supervisor with one engine YAML, records a bag, analyses it, and
prints where the bag, CSV and plots are.  ``--compare`` runs the baseline
trajectory too and compares the two runs.  ``--trace FILE`` plays a drive-cycle
trace (CSV of time_s,speed_rpm) instead of a profile, records its full-rate
topics only in windows around every Nth valve event (``--windows N``) and
analyses the valve train's energy per speed band.  A progress bar shows the
engine time played and the real-time factor.  Ctrl-C, SIGTERM or SIGHUP, once or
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

import yaml
from ctamd_model import TOPOLOGIES
from ctamd_runtime.network import isolate
from ctamd_testing.process import ros_env

from .profile import ProfileError, load_speed
from .progress import LogFollower, ProgressBar, progress_time
from .suite import METHODS, default_params_file, stop_order, suite_nodes, write_run_params
from .supervisor import Interrupted, StopSignals, Supervisor

DEFAULT_PROFILE = '1500:0.16,3000:0.08,6000~0.1,6000:0.1'


ECHOED = re.compile(r'\]:? (t=.*|playing .*|profile finished.*)$')
# --trace: a full-rate window (about 25 ms, 40 MB/s) around every 2000th valve event (a 600 s drive cycle has
# about 540,000): about 270 MB of windows in a bag of about 0.7 GB (docs/running.md).
TRACE_WINDOWS_EVERY = 2000


def _follow(follower: LogFollower, bar: ProgressBar, echo_steps: bool):
    """The speed-profile node's new log lines: progress to the bar, the rest echoed."""
    for line in follower.new_lines():
        t = progress_time(line)
        if t is not None:
            bar.update(t)
        m = ECHOED.search(line)
        if m and (echo_steps or not m.group(1).startswith('t=')):
            bar.echo(f'[engine] {m.group(1)}')


def window_params(every_n: int, times: str = '') -> dict:
    """The recorder's parameters of a windowed recording (every_n 0 and no times: full rate, {})."""
    if not every_n and not times:
        return {}
    return {'windowed': True, 'window_every_n_events': int(every_n), 'window_times': times}


def add_node_params(run_params: Path, nodes: dict) -> Path:
    """Add per-node parameters (node → {key: value}) to the run's YAML, in place."""
    doc = yaml.safe_load(run_params.read_text()) or {}
    for node, values in nodes.items():
        if values:
            doc.setdefault(node, {}).setdefault('ros__parameters', {}).update(values)
    run_params.write_text(yaml.safe_dump(doc, sort_keys=False))
    return run_params


def run_once(run_dir: Path, *, profile: str, method: str, topology: str | None, params: Path,
             timeout: float, echo=print, signals: StopSignals | None = None, trace: Path | None = None,
             recorder: dict | None = None, stream=None, composed: bool = False) -> tuple[str, Path]:
    """One supervised run; returns (outcome, bag path).

    ``trace``: a drive-cycle CSV played instead of ``profile``; ``recorder``: extra
    recorder parameters (:func:`window_params`).  ``signals``: the main job's
    StopSignals (a stop signal during the run ends it as 'interrupted'; none
    interrupts the stop of the nodes).  ``composed``: the composed engine in place
    of the sim and the driver (suite_nodes).
    """
    signals = signals or StopSignals()
    run_dir.mkdir(parents=True, exist_ok=True)
    speed = load_speed(profile, str(trace) if trace else '')
    run_params = write_run_params(params, run_dir / 'engine.yaml', method=method, topology=topology,
                                  initial_rpm=float(speed.speed(0.0)))
    add_node_params(run_params, {'recorder': recorder or {},
                                 'speed_profile': {'trace_file': str(Path(trace).resolve())} if trace else {}})
    bag = run_dir / 'bag'
    nodes = suite_nodes(profile=str(trace) if trace else profile, bag_path=bag, composed=composed)
    sup = Supervisor(nodes, run_params, log_dir=run_dir / 'logs', env=ros_env(), echo=echo)
    outcome = 'interrupted'
    t0 = time.monotonic()
    bar = ProgressBar(speed.duration, f'{method} ', stream=stream)
    try:
        try:
            sup.start(progress=r'presolve|planner ready')
        except (RuntimeError, TimeoutError) as e:
            echo(f'[engine] {e}')
            return 'failed:start', bag
        follower = LogFollower(run_dir / 'logs' / 'speed_profile.log')
        deadline = t0 + timeout
        while True:
            outcome = sup.wait(until_exit='speed_profile', timeout=1.0)
            _follow(follower, bar, echo_steps=trace is None)
            if outcome != 'timeout':
                break
            if time.monotonic() > deadline:
                bar.echo(f'[engine] run exceeded {timeout:.0f} s wall time; stopping')
                break
    except KeyboardInterrupt as e:
        bar.close()
        echo(f'\n[engine] {_what(e)}: stopping the suite (the bag is kept)')
        outcome = 'interrupted'
    finally:
        bar.close()
        with signals.shielded():
            sup.stop(stop_order(nodes))
    if signals.first is not None:          # (also when it came during the stop)
        outcome = 'interrupted'
    echo(f'[engine] run {outcome} after {time.monotonic() - t0:.1f} s wall; bag: {bag}')
    if bar.first is not None:
        echo(f'[engine] engine time {bar.engine_s:.2f} s, real-time factor {bar.rate:.3g} (after start-up)')
    return outcome, bag


def _what(e: BaseException) -> str:
    return 'Ctrl-C' if not isinstance(e, Interrupted) or e.signum == signal.SIGINT else str(e)


def main(argv=None):
    ap = argparse.ArgumentParser(prog='engine', description=__doc__.split('\n')[0])
    ap.add_argument('--profile',
                    help='speed profile: YAML file or "RPM:S,RPM~S,..." in simulated seconds '
                         f'(default {DEFAULT_PROFILE})')
    ap.add_argument('--trace', type=Path,
                    help='drive-cycle trace instead of a profile: CSV with a time_s,speed_rpm header '
                         '(e.g. ctamd_bringup/config/traces/drive_cycle_600s.csv)')
    ap.add_argument('--windows', type=int,
                    help='record the full-rate topics only in windows around every Nth valve event, decimated '
                         f'elsewhere (default: {TRACE_WINDOWS_EVERY} with --trace, else everything at full rate; '
                         '0 = full rate)')
    ap.add_argument('--window-times', default='',
                    help="fixed full-rate windows too: 'START-END,...' in simulated s (turns windowing on)")
    ap.add_argument('--method', choices=METHODS, default='nelder_mead', help='trajectory kind')
    ap.add_argument('--compare', action='store_true', help='also run the baseline and compare')
    ap.add_argument('--topology', choices=TOPOLOGIES, help='drive topology (default: the YAML)')
    ap.add_argument('--params', type=Path, help='engine YAML (default: ctamd_bringup/config/engine.yaml)')
    ap.add_argument('--out', type=Path, help='run folder (default: runs/<date-time>)')
    ap.add_argument('--timeout', type=float,
                    help='wall-time limit per run, s (default 1200, plus 50 per engine second of a trace)')
    ap.add_argument('--composed', action='store_true',
                    help='run the driver and the sim as one composed engine (one process, one loop, as fast '
                         'as the machine allows) instead of the lock-step pair (the default with --trace)')
    ap.add_argument('--lockstep', action='store_true',
                    help='with --trace: the separate sim and driver nodes in lock-step, not the composed engine')
    a = ap.parse_args(argv)
    if a.trace and a.profile:
        ap.error('give --profile or --trace, not both')
    a.profile = a.profile or DEFAULT_PROFILE
    if a.windows is not None and a.windows < 0:
        ap.error('--windows must be >= 0')
    try:
        speed = load_speed(a.profile, str(a.trace) if a.trace else '')
        from .recording import parse_windows
        parse_windows(a.window_times)
    except (ProfileError, ValueError) as e:
        ap.error(str(e))
    if a.timeout is None:
        a.timeout = 1200.0 + (50.0 * speed.duration if a.trace else 0.0)
    every = a.windows if a.windows is not None else (TRACE_WINDOWS_EVERY if a.trace else 0)
    a.recorder = window_params(every, a.window_times)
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
        what = f'trace {a.trace}' if a.trace else f'profile {a.profile}'
        print(f'[engine] === {method} run: {what} ===', flush=True)
        outcome, bag = run_once(out / method, profile=a.profile, method=method, topology=a.topology,
                                params=Path(params), timeout=a.timeout, signals=signals, trace=a.trace,
                                recorder=a.recorder, composed=a.composed or (a.trace is not None and not a.lockstep))
        if outcome == 'interrupted':
            print(f'[engine] interrupted; the bag so far is readable: {bag}')
            return signals.exit_code or 130
        if outcome != 'done':
            print(f'[engine] run failed ({outcome}); logs in {out / method / "logs"}', file=sys.stderr)
            return 1
        bags.append(bag)
    try:
        from .analyze import analyse, compare
        until = load_speed('', str(a.trace)).duration if a.trace else None
        results = [analyse(bag, bag.parent / 'analysis', until=until) for bag in bags]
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
