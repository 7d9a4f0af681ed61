"""plan_map: build a plan map over engine speed x bus voltage x gas force x valve kind x direction.

    ros2 run ctamd_planner plan_map --rpm 500:7000:250 --bus-voltage 36,48 --gas-force 0,150 \\
        --kind intake,exhaust --method nelder_mead --out maps/run1 [--reference] \\
        [--scheduler tcp://host:8786 | --workers N] [--model-file F]

Solves run in local processes (``--workers``, default: all cores) or on a Dask
cluster (``--scheduler``).  Writes the map folder (map_file.py) and its plots
(map_plots.py); one progress line per finished point and chain on stderr.  Exit 0 when
the map is written (unsolvable points are in it with their status), 2 for bad
arguments (one line), 1 when the executor fails.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
import uuid
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context

from ctamd_model import ParameterError, load_suite

from .map_build import MAP_METHODS, MapSpec, build_map
from .map_plots import write_plots
from .phase_plane import DIRECTIONS, VALVE_KINDS
from .request import GAS_FORCE_MAX, OVERRIDE_RANGES
from .service import ServiceConfig

PROG = 'plan_map'
MAX_SPEEDS = 2000
RPM_MAX = 1.0e5


class UsageError(Exception):
    """A bad argument: reported as one line, exit 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # argparse prints usage + error: one line is enough
        raise UsageError(message)


def _numbers(text: str, what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise UsageError(f'{what} must be comma-separated numbers, got {text!r}') from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise UsageError(f'{what} must be finite numbers, got {text!r}')
    return sorted(set(vals))


def parse_speeds(text: str) -> list[float]:
    """'START:STOP:STEP' (inclusive) or 'a,b,c' rpm."""
    if ':' in text:
        parts = text.split(':')
        try:
            lo, hi, step = (float(p) for p in parts)
        except ValueError:
            raise UsageError(f'--rpm START:STOP:STEP needs three numbers, got {text!r}') from None
        if not all(math.isfinite(v) for v in (lo, hi, step)) or step <= 0 or hi < lo:
            raise UsageError(f'--rpm {text!r}: need START <= STOP and STEP > 0')
        n = int(math.floor((hi - lo) / step + 1e-9)) + 1
        if n > MAX_SPEEDS:
            raise UsageError(f'--rpm {text!r} gives {n} speeds, at most {MAX_SPEEDS}')
        speeds = [lo + i * step for i in range(n)]
    else:
        speeds = _numbers(text, '--rpm')
    if not all(0 < v <= RPM_MAX for v in speeds) or len(speeds) > MAX_SPEEDS:
        raise UsageError(f'--rpm speeds must be in (0, {RPM_MAX:g}] rpm, at most {MAX_SPEEDS} of them')
    return speeds


def _names(text: str, what: str, allowed) -> tuple:
    vals = tuple(dict.fromkeys(v.strip() for v in text.split(',') if v.strip()))
    bad = [v for v in vals if v not in allowed]
    if not vals or bad:
        raise UsageError(f'{what} must be a comma-separated subset of {",".join(allowed)}, got {text!r}')
    return vals


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description='Build a plan map (metrics, gaps, plan data, plots).')
    p.add_argument('--rpm', default='500:7000:250', help='speeds: START:STOP:STEP (inclusive) or a,b,c rpm')
    p.add_argument('--bus-voltage', default='', help="bus voltages a,b,... V ('' = the model's)")
    p.add_argument('--gas-force', default='0', help='gas force peaks a,b,... N (> 0: exhaust opening only)')
    p.add_argument('--kind', default='intake', help='valve kinds: intake,exhaust')
    p.add_argument('--direction', default='open,close', help='directions: open,close')
    p.add_argument('--method', default='nelder_mead', choices=MAP_METHODS, help='planner method')
    p.add_argument('--out', required=True, help='map folder to write')
    p.add_argument('--reference', action='store_true', help='solve the reference too and record the gap')
    p.add_argument('--model-file', default='', help="model YAML ('' = the shipped defaults)")
    p.add_argument('--scheduler', default='', help='Dask scheduler address (tcp://host:8786); default: '
                   'local processes')
    p.add_argument('--workers', type=int, default=os.cpu_count() or 1, help='local worker processes')
    d = ServiceConfig()             # the planner node's defaults
    p.add_argument('--max-evaluations', type=int, default=d.max_evaluations, help='Nelder-Mead budget per solve')
    p.add_argument('--hump-velocity', type=float, default=d.hump_velocity, help='planned far-hump speed, m/s')
    p.add_argument('--time-margin', type=float, default=d.time_margin,
                   help='plans meet (1 - margin) x the time limits')
    p.add_argument('--reference-time-limit', type=float, default=d.reference_time_limit, help='s per reference solve')
    p.add_argument('--solve-time-limit', type=float, default=d.solve_time_limit, help='s per solve')
    p.add_argument('--no-plots', action='store_true', help='write the map only')
    return p


def map_spec(args) -> MapSpec:
    """The MapSpec of parsed arguments; UsageError for anything out of range or contradictory."""
    speeds = parse_speeds(args.rpm)
    try:
        model = load_suite(args.model_file)
    except ParameterError as e:
        raise UsageError(f'--model-file: {e}') from None
    buses = _numbers(args.bus_voltage, '--bus-voltage') if args.bus_voltage.strip() else [model.drive.bus_voltage]
    vmax = OVERRIDE_RANGES['bus_voltage']
    if not all(0 < v <= vmax for v in buses):
        raise UsageError(f'--bus-voltage values must be in (0, {vmax:g}] V, got {args.bus_voltage!r}')
    for v in buses:
        try:
            load_suite(args.model_file, {'drive': {'bus_voltage': v}})
        except ParameterError as e:
            raise UsageError(f'--bus-voltage {v:g}: {e}') from None
    gases = _numbers(args.gas_force, '--gas-force')
    if not all(0 <= g <= GAS_FORCE_MAX for g in gases):
        raise UsageError(f'--gas-force values must be in [0, {GAS_FORCE_MAX:g}] N, got {args.gas_force!r}')
    kinds = _names(args.kind, '--kind', VALVE_KINDS)
    directions = _names(args.direction, '--direction', DIRECTIONS)
    if any(g > 0 for g in gases) and not ('exhaust' in kinds and 'open' in directions):
        raise UsageError('--gas-force > 0 applies to exhaust opening only: add exhaust to --kind and open to '
                         '--direction')
    if args.workers < 1:
        raise UsageError(f'--workers must be >= 1, got {args.workers}')
    if args.max_evaluations < 10:
        raise UsageError(f'--max-evaluations must be >= 10, got {args.max_evaluations}')
    if not (math.isfinite(args.hump_velocity) and 0 < args.hump_velocity < model.limits.landing_velocity_max):
        raise UsageError(f'--hump-velocity must be in (0, {model.limits.landing_velocity_max:g}) m/s')
    if not (math.isfinite(args.time_margin) and 0 <= args.time_margin < 0.2):
        raise UsageError(f'--time-margin must be in [0, 0.2), got {args.time_margin:g}')
    for name in ('reference_time_limit', 'solve_time_limit'):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f'--{name.replace("_", "-")} must be > 0, got {v:g}')
    return MapSpec(tuple(speeds), tuple(buses), tuple(gases), kinds, directions, args.method, args.reference,
                   args.model_file, args.max_evaluations, args.hump_velocity, args.time_margin,
                   args.reference_time_limit, args.solve_time_limit)


class QueueSink:
    """A chain's progress into a multiprocessing (Manager) queue the main process drains."""

    def __init__(self, queue):
        self.queue = queue

    def __call__(self, item):
        self.queue.put(item)


class DaskEventSink:
    """A chain's progress as a Dask worker event on ``topic`` (the client subscribes to it)."""

    def __init__(self, topic: str):
        self.topic = topic

    def __call__(self, item):
        from distributed import get_worker
        get_worker().log_event(self.topic, item)


@contextmanager
def executor_for(args, on_point):
    """(executor, sink, description): a Dask cluster's executor, or a local process pool;
    ``on_point(summary)`` gets each point's progress from the workers."""
    if args.scheduler:
        from distributed import Client
        with Client(args.scheduler, timeout='20s') as client:
            topic = f'plan_map-{uuid.uuid4().hex}'
            client.subscribe_topic(topic, lambda event: on_point(event[1]))
            yield client.get_executor(), DaskEventSink(topic), f'Dask scheduler {args.scheduler}'
    else:
        ctx = get_context('spawn')       # the workers start clean (no copies of this process's threads or locks)
        with ctx.Manager() as mgr, ProcessPoolExecutor(max_workers=args.workers, mp_context=ctx) as ex:
            queue = mgr.Queue()
            drain = threading.Thread(target=lambda: [on_point(x) for x in iter(queue.get, None)], daemon=True)
            drain.start()
            try:
                yield ex, QueueSink(queue), f'{args.workers} local processes'
            finally:
                queue.put(None)          # every point was queued before its chain returned
                drain.join(10.0)


class Progress:
    """The progress lines on stderr: one per finished point (count, elapsed, ETA) and per finished chain."""

    def __init__(self, n_points: int, labels: Counter):
        self.n, self.labels = n_points, labels      # labels: chain key → map series it fills
        self.done = 0
        self.t0 = time.monotonic()
        self.lock = threading.Lock()

    def point(self, item: dict):
        with self.lock:
            self.done += self.labels[tuple(item['chain'])]
            elapsed = time.monotonic() - self.t0
            eta = elapsed / self.done * (self.n - self.done)
            what = f'{1e3 * item["loss"]:.4g} mJ' if item['status'] == 'ok' else \
                f'{item["status"]}{" (" + item["limit"] + ")" if item["limit"] else ""}'
            print(f'{PROG}: point {self.done}/{self.n} {item["label"]} @ {item["rpm"]:g} rpm: {what} | '
                  f'elapsed {elapsed:.1f} s, ETA {eta:.0f} s', file=sys.stderr, flush=True)

    def chain(self, n, total, result, _elapsed):
        st = Counter(p.status for p in result.points)
        elapsed = time.monotonic() - self.t0
        with self.lock:
            print(f'{PROG}: chain {n}/{total} {result.spec.label()}: '
                  f'{", ".join(f"{c} {s}" for s, c in sorted(st.items()))} | elapsed {elapsed:.1f} s',
                  file=sys.stderr, flush=True)


def main(argv=None) -> int:
    try:
        args = parser().parse_args(argv)
        spec = map_spec(args)
    except UsageError as e:
        print(f'{PROG}: error: {e}', file=sys.stderr)
        return 2
    t0 = time.monotonic()
    chains = spec.chains()
    n_points = len(spec.labelled()) * len(spec.speeds)
    labels = Counter((v, g, k if g > 0 else 'intake', d) for v, g, k, d in spec.labelled())
    try:
        progress = Progress(n_points, labels)
        with executor_for(args, progress.point) as (ex, sink, where):
            print(f'{PROG}: {n_points} points in {len(chains)} chains ({len(spec.speeds)} speeds each), method '
                  f'{spec.method}{", with reference" if spec.reference else ""}, on {where}',
                  file=sys.stderr, flush=True)
            pm = build_map(spec, ex, progress.chain, sink)
    except KeyboardInterrupt:
        print(f'{PROG}: interrupted', file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - an executor / cluster failure: one line, no traceback
        print(f'{PROG}: error: {type(e).__name__}: {e}', file=sys.stderr)
        return 1
    out = pm.save(args.out)
    plots = [] if args.no_plots else write_plots(pm, out)
    st = Counter(p.status for p in pm.points)
    print(f'{PROG}: wrote {out} ({len(pm.points)} points: {", ".join(f"{c} {s}" for s, c in sorted(st.items()))}; '
          f'map digest {pm.meta.digest()}, model {pm.meta.model_digest}'
          f'{", plots " + ", ".join(p.name for p in plots) if plots else ""}) in {time.monotonic() - t0:.1f} s',
          file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
