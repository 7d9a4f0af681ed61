#!/usr/bin/env python3
"""Benchmark the CTAMD planner: one row per grid speed, then service latency between processes.

    source scripts/env.sh
    python scripts/bench_planner.py                          # default grid, NM budget 15000
    python scripts/bench_planner.py --grid 6000 --uncached 3
    python scripts/bench_planner.py --max-evaluations 3000 --skip-latency --json out.json
    python scripts/bench_planner.py map                      # the dense map: build, interpolation, deadband
    python scripts/bench_planner.py latency --cache-dir D    # served latency of 1000 random speeds (map in D)
    python scripts/bench_planner.py node-latency --quiet     # the same through a real planner node process
    python scripts/bench_planner.py table --refine --quiet   # the served plans at 27 speeds and off the nodes
    python scripts/bench_planner.py --solves --grid 500 1500 3000 4500 6000 7000   # solver timing only

Mode ``map`` (see main_map) builds the dense plan map cold as the node does and
measures it; mode ``latency`` times the in-process serving of random speeds
from a built map; mode ``node-latency`` starts the installed planner node on
the built map (its presolve finds every node cached) and times plan_trajectory
round trips from a client process at random speeds (median, p95, p99, max);
mode ``table`` prints the served plan's loss against the reference (the
collocation optimum) and Nelder–Mead at that exact speed, at the 27 speeds
500..7000 every 250 rpm and at the same speeds + 62.5 rpm (off the map nodes).

--solves: per speed, one Nelder–Mead solve straight on the phase plane (no service,
no cache), cold (generic start; median wall and CPU time of 3) and warm-started
from the next faster speed's solution, its evaluations and loss, and the gap to
the collocation optimum (--yardstick reference: the SLSQP one, which still pins
I = 0 past the far hump).

Table (direction --direction, default opening; the model of --model-file or
ctamd_model's defaults): ohmic loss of the cubic baseline, of Nelder–Mead and
of the reference optimum and the NM gap to it; the transition time the NM plan
uses (5–95 % and seat-to-stop) against what the speed allows; landing velocity,
peak current and voltage; the current sign and the switches it needs
(bipolar → H-bridge, 4; one sign → 1); NM evaluations and wall time.  The
solves go through ctamd_planner.service exactly as the node makes them
(fastest speed first, each slower one warm-started from its neighbour) into a
fresh cache folder.

Latency: the installed planner runs as a subprocess (its own free ROS
domain, discovery on localhost) on that cache folder, a client in this process
times plan_trajectory round trips: cached requests (the grid, both
directions) and uncached ones (speeds between the grid points: each a new
warm-started Nelder–Mead solve).  The node is stopped with SIGINT, then SIGTERM.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path

from ctamd_model import SuiteParams
from ctamd_planner.cache import PlanCache
from ctamd_planner.errors import PlannerError
from ctamd_planner.service import PlannerService, PlanRequest, ServiceConfig


def pct(values, q):
    v = sorted(values)
    if not v:
        return float('nan')
    k = (len(v) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return v[lo] + (v[hi] - v[lo]) * (k - lo)


# -- the table ----------------------------------------------------------------------------
def solve_rows(svc: PlannerService, grid, direction, log=print, gas_force=0.0):
    """With ``gas_force`` > 0 the NM and reference plans are exhaust openings against it
    (the baseline, an inverse-dynamics cubic, stays the nominal one)."""
    rows = []
    kind = 'exhaust' if gas_force > 0 else 'intake'
    for rpm in sorted(grid, reverse=True):
        row = {'rpm': rpm}
        req = PlanRequest(rpm, kind, direction, gas_force_peak=gas_force)
        try:
            b = svc.plan(PlanRequest(rpm, 'intake', direction, 'baseline')).metrics
            row['baseline'] = b['ohmic_loss']
            row['baseline_sign'] = b['current_sign']
        except PlannerError as e:
            row['baseline'], row['baseline_error'] = float('nan'), str(e)
        t0 = time.perf_counter()
        try:
            s = svc.plan(req)
            m = s.metrics
            row.update(nm=m['ohmic_loss'], method=s.solved.method, t_5_95=m['t_5_95'], t_5_95_limit=m['t_5_95_limit'],
                       duration=m['duration'], duration_limit=m['duration_limit'],
                       landing=m['landing_velocity'], i_peak=m['peak_current'], v_peak=m['peak_voltage'],
                       sign=m['current_sign'], switches=m['switches_needed'], evaluations=m['evaluations'],
                       nm_wall=m['solve_wall_time'], supply=m['supply_energy'])
        except PlannerError as e:
            row.update(nm=float('nan'), nm_error=f'code {e.code}: {e}')
        row['nm_total_wall'] = time.perf_counter() - t0
        t0 = time.perf_counter()
        try:
            r = svc.plan(PlanRequest(rpm, kind, direction, 'reference', gas_force_peak=gas_force)).metrics
            row['reference'] = r['ohmic_loss']
            row['ref_wall'] = r['solve_wall_time']
        except PlannerError as e:
            row['reference'], row['ref_error'] = float('nan'), f'code {e.code}: {e}'
        row['ref_total_wall'] = time.perf_counter() - t0
        if math.isfinite(row.get('nm', math.nan)) and math.isfinite(row.get('reference', math.nan)):
            row['gap'] = row['nm'] / row['reference'] - 1.0
        log(f'[bench] {rpm:g} rpm: NM {row.get("nm", float("nan")):.4g} J '
            f'({row.get("nm_error", "ok")}), reference {row.get("reference", float("nan")):.4g} J '
            f'({row.get("ref_error", "ok")}), baseline {row.get("baseline", float("nan")):.4g} J')
        rows.append(row)
    return sorted(rows, key=lambda r: r['rpm'])


def print_table(rows, direction, budget, gas_force=0.0):
    gas = f', exhaust against a {gas_force:g} N gas force' if gas_force > 0 else ''
    print(f'\nCTAMD planner, {direction}ing{gas}, Nelder–Mead budget {budget}, one row per grid speed')
    hdr = ('rpm', 'E_base J', 'E_NM J', 'E_ref J', 'gap %', 't5-95 ms', '(limit)', 'total ms', '(limit)',
           'v_land m/s', 'I_pk A', 'V_pk V', 'sign', 'switches', 'NM evals', 'NM wall s')
    fmt = '{:>6} {:>9} {:>8} {:>8} {:>6} {:>8} {:>7} {:>8} {:>7} {:>10} {:>7} {:>7} {:>5} {:>8} {:>8} {:>9}'
    print(fmt.format(*hdr))
    print('-' * 134)

    def f(v, spec):
        return format(v, spec) if isinstance(v, (int, float)) and math.isfinite(v) else '-'
    for r in rows:
        sign = {1: '+', -1: '-', 0: '0', 2: '+/-'}.get(r.get('sign'), '-')
        print(fmt.format(f(r['rpm'], '.0f'), f(r.get('baseline'), '.4f'), f(r.get('nm'), '.4f'),
                         f(r.get('reference'), '.4f'), f(100 * r['gap'], '.1f') if 'gap' in r else '-',
                         f(1e3 * r.get('t_5_95', math.nan), '.3f'), f(1e3 * r.get('t_5_95_limit', math.nan), '.2f'),
                         f(1e3 * r.get('duration', math.nan), '.3f'), f(1e3 * r.get('duration_limit', math.nan), '.2f'),
                         f(r.get('landing'), '.3f'), f(r.get('i_peak'), '.1f'), f(r.get('v_peak'), '.1f'), sign,
                         f(r.get('switches'), 'd'), f(r.get('evaluations'), 'd'), f(r.get('nm_wall'), '.1f')))
    for r in rows:
        for k in ('nm_error', 'ref_error', 'baseline_error'):
            if k in r:
                print(f'  {r["rpm"]:g} rpm {k.split("_")[0]}: {r[k]}')
        if r.get('method') == 'reference':
            print(f'  {r["rpm"]:g} rpm: Nelder–Mead missed; the node serves the reference plan (fallback)')
        if 'gap' in r and r['gap'] < -1e-3:
            print(f'  {r["rpm"]:g} rpm: the reference ended above Nelder–Mead (SLSQP stopped on its iteration '
                  'limit): the gap is negative')
    print('  baseline: the cubic-in-time (constant-torque BLDC) trajectory with the same 5-95 % time; '
          'it needs current of both signs (H-bridge, 4 switches)')


# -- latency between two processes ------------------------------------------------------------
def measure_latency(cache_dir, grid, budget, n_cached, n_uncached, direction, model_file, log=print):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from ctamd_interfaces.srv import PlanTrajectory
    from ctamd_testing.domain import free_domain
    from ctamd_testing.process import NodeProcess, executable_path, ros_env
    from ctamd_testing.ros import RosHarness
    try:
        exe = executable_path('ctamd_planner', 'planner')
    except FileNotFoundError as e:
        raise SystemExit(f'{e}: bash scripts/setup.sh')
    domain = free_domain()
    # no dense map: the uncached speeds between the grid points are timed as the solves they are
    args = ['-p', f'cache_dir:={cache_dir}', '-p', 'presolve:=false', '-p', 'map.enabled:=false',
            '-p', f'max_evaluations:={budget}',
            '-p', 'speed_grid_rpm:=[' + ','.join(f'{g:.1f}' for g in grid) + ']']
    if model_file:
        args += ['-p', f'model_file:={model_file}']
    logf = Path(cache_dir) / 'planner.log'
    proc = NodeProcess([str(exe)], ros_env(domain), logf, ros_args=args)
    proc.start()
    ros = RosHarness('bench_planner_client', domain)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64, reliability=ReliabilityPolicy.RELIABLE)
    cli = ros.client(PlanTrajectory, '/planner/plan_trajectory', qos)
    out = {'cached': [], 'uncached': [], 'errors': []}
    try:
        if not ros.wait_for_service(cli, 30.0):
            raise SystemExit(f'planner did not come up; log {logf}')

        def call(rpm, d, timeout=900.0):
            r = PlanTrajectory.Request()
            r.engine_speed_rpm, r.valve_kind, r.direction = float(rpm), 'intake', d
            t0 = time.perf_counter()
            f = ros.send(cli, r)
            ros.spin_until(f.done, timeout, 0.01)
            dt = time.perf_counter() - t0
            res = f.result() if f.done() else None
            return dt, res

        for i in range(3):                 # warm-up (connections, the node's verification memo)
            call(grid[i % len(grid)], direction)
        for i in range(n_cached):
            rpm, d = grid[i % len(grid)], direction      # the table solved this direction
            dt, res = call(rpm, d)
            if res is None or res.code != 0 or not res.from_cache:
                out['errors'].append(f'cached {rpm:g} {d}: {None if res is None else (res.code, res.message)}')
            else:
                out['cached'].append(dt)
        pts = sorted(grid)
        mids = [0.5 * (a + b) for a, b in zip(pts[:-1], pts[1:])] or [pts[0] * 0.9]
        speeds = [mids[i % len(mids)] + 37.0 * (i // len(mids)) for i in range(n_uncached)]
        for rpm in speeds:
            dt, res = call(rpm, direction)
            if res is None or res.code != 0 or res.from_cache:
                out['errors'].append(f'uncached {rpm:g}: {None if res is None else (res.code, res.message)}')
            else:
                out['uncached'].append(dt)
                log(f'[bench] uncached {rpm:g} rpm: {dt:.2f} s')
    finally:
        ros.close()
        rc = proc.stop()
        out['node_exit'] = rc
    return out


def print_latency(lat):
    print('\nplan_trajectory service latency between two processes (client round trip, wall clock):')
    for k in ('cached', 'uncached'):
        v = lat[k]
        if v:
            print(f'  {k:>8}: n={len(v):4d}  median {1e3 * statistics.median(v):9.2f} ms   '
                  f'p99 {1e3 * pct(v, 99):9.2f} ms   max {1e3 * max(v):9.2f} ms')
        else:
            print(f'  {k:>8}: no samples')
    for e in lat['errors']:
        print(f'  error: {e}')
    print(f'  node exit code after SIGINT: {lat.get("node_exit")}')


# -- the dense map ----------------------------------------------------------------------------
def map_service(cache_dir, map_cfg, budget, suite=None, log=None):
    from ctamd_planner.scheduler import SolveScheduler
    cfg = ServiceConfig(max_evaluations=budget, reference_time_limit=60.0, solve_time_limit=36000.0)
    svc = PlannerService(suite, PlanCache(cache_dir), cfg, log=log or (lambda m: None), map_config=map_cfg)
    return svc, SolveScheduler(svc, workers=map_cfg.chains)


class _Log:
    def __init__(self, quiet=False):
        self.quiet = quiet

    def info(self, msg, **kw):
        if not self.quiet:
            print(f'[planner] {msg}', flush=True)

    warning = error = info


def build_map(svc, sched, quiet=False):
    """Build the map as the node's presolve does; wall time in s."""
    from ctamd_planner.frontend import FrontEndConfig, PlannerFrontEnd
    fe = PlannerFrontEnd(svc, sched, FrontEndConfig(presolve=True), _Log(quiet))
    t0 = time.perf_counter()
    fe.presolve()
    return time.perf_counter() - t0


def exact_loss(svc, job, x0, budget):
    """A Nelder–Mead at exactly this speed from x0 (the yardstick of one served plan)."""
    from ctamd_planner.optimiser import nelder_mead
    from ctamd_planner.phase_plane import PhaseGrid
    r = nelder_mead(PhaseGrid(job.problem), x0=x0, max_evaluations=budget)
    return r.profile.loss if r.profile is not None and r.profile.feasible else math.nan, r.x


def interpolation_rows(svc, directions, fractions=(0.25, 0.5, 0.75), budget=6000):
    """At fractions between every two neighbouring nodes: the served (in-between) plan's loss and
    the loss of a Nelder–Mead at that exact speed warm-started from it (and from the nodes)."""
    dense = svc.map
    rows = []
    for d in directions:
        for lo, hi in zip(dense.nodes[:-1], dense.nodes[1:]):
            for f in fractions:
                rpm = round(lo + f * (hi - lo), 1)
                job = svc.resolve(PlanRequest(rpm, 'intake', d))
                s = dense.serve(job)
                if s is None:
                    rows.append({'rpm': rpm, 'direction': d, 'served': math.nan, 'note': 'nothing served'})
                    continue
                served = s.plan.metrics()['ohmic_loss']
                x0 = dense.node(job.problem, hi).x
                ex, _ = exact_loss(svc, job, x0, budget)
                rows.append({'rpm': rpm, 'direction': d, 'served': served, 'exact': ex,
                             'ratio': served / ex if ex > 0 else math.nan, 'note': s.note})
    return rows


def deadband_rows(svc, speeds, fractions, budget=6000):
    """Loss of the exact plan for n run at n·(1 − f) (the valve motion of a plan does not depend on
    the engine speed) over the exact plan for n·(1 − f): what a plan made for a speed above costs."""
    dense = svc.map
    rows = []
    for n in speeds:
        job = svc.resolve(PlanRequest(n, 'intake', 'open'))
        ln, xn = exact_loss(svc, job, dense.node(job.problem, dense.bracket(n)[1]).x, budget)
        for f in fractions:
            lower = svc.resolve(PlanRequest(n * (1 - f), 'intake', 'open'))
            ll, _ = exact_loss(svc, lower, xn, budget)
            rows.append({'rpm': n, 'frac': f, 'loss_n': ln, 'loss_lower': ll, 'ratio': ln / ll if ll > 0 else math.nan})
    return rows


def serve_latency(svc, n, lo, hi, seed=1):
    """Wall time of answering n random speeds (both directions) from the map: resolve, the map's
    in-between plan (or the cache), sampling and the final check, as the node's callback does."""
    import random
    rng = random.Random(seed)
    times, kinds = [], {}
    for _ in range(n):
        req = PlanRequest(round(rng.uniform(lo, hi), 2), 'intake', rng.choice(('open', 'close')))
        t0 = time.perf_counter()
        job = svc.resolve(req)
        s = svc.instant(job)
        if s is None:
            raise SystemExit(f'nothing served at {req.engine_speed_rpm:g} rpm {req.direction}: is the map built?')
        svc.serve(job, s)
        times.append(time.perf_counter() - t0)
        k = s.note.split(' between')[0].split(' (')[0] if s.note else 'exact'
        kinds[k] = kinds.get(k, 0) + 1
    return times, kinds


def node_latency(cache_dir, mc, budget, n, seed=2, log=print, node_params=()):
    """plan_trajectory round trips to a real planner node serving the map built in ``cache_dir``: n
    random speeds in the map's range (both directions, intake), after the node's presolve found
    every node cached.  Returns the times (s) and how each answer was served."""
    import random
    import re

    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from ctamd_interfaces.srv import PlanTrajectory
    from ctamd_testing.domain import free_domain
    from ctamd_testing.process import NodeProcess, executable_path, ros_env
    from ctamd_testing.ros import RosHarness
    try:
        exe = executable_path('ctamd_planner', 'planner')
    except FileNotFoundError as e:
        raise SystemExit(f'{e}: bash scripts/setup.sh')
    domain = free_domain()
    load = Path('/proc/loadavg').read_text().split()[:3] if Path('/proc/loadavg').exists() else '?'
    args = ['-p', f'cache_dir:={cache_dir}', '-p', 'presolve:=true', '-p', f'max_evaluations:={budget}',
            '-p', f'map.min_rpm:={mc.min_rpm:.1f}', '-p', f'map.max_rpm:={mc.max_rpm:.1f}',
            '-p', f'map.step_rpm:={mc.step_rpm:.1f}', '-p', f'map.refine:={str(mc.refine).lower()}']
    for kv in node_params:
        args += ['-p', kv]
    logf = Path(cache_dir) / 'planner_node.log'
    proc = NodeProcess([str(exe)], ros_env(domain), logf, ros_args=args)
    proc.start()
    ros = RosHarness('bench_planner_latency', domain)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64, reliability=ReliabilityPolicy.RELIABLE)
    cli = ros.client(PlanTrajectory, '/planner/plan_trajectory', qos)
    out = {'times': [], 'kinds': {}, 'errors': [], 'provisional': 0, 'again': [], 'load': ' '.join(load)}
    rng = random.Random(seed)
    asked = []
    try:
        if not ros.wait_for_service(cli, 60.0):
            raise SystemExit(f'planner did not come up; log {logf}')
        proc.wait_for_log(r'presolve done', 600.0)       # every node found in the cache: the map is built

        def call(rpm, d):
            r = PlanTrajectory.Request()
            r.engine_speed_rpm, r.valve_kind, r.direction = float(rpm), 'intake', d
            t0 = time.perf_counter()
            f = ros.send(cli, r)
            ros.spin_until(f.done, 60.0, 0.01)
            return time.perf_counter() - t0, (f.result() if f.done() else None)

        for i in range(5):          # warm-up (connections, first allocations)
            call(mc.min_rpm + 100.0 * i, 'open')
        for i in range(n):
            rpm, d = round(rng.uniform(mc.min_rpm, mc.max_rpm), 2), rng.choice(('open', 'close'))
            asked.append((rpm, d))
            dt, res = call(rpm, d)
            if res is None or res.code != 0:
                out['errors'].append(f'{rpm:g} {d}: {None if res is None else (res.code, res.message)}')
                continue
            out['times'].append(dt)
            out['provisional'] += int(res.provisional)
            m = re.search(r'; (interpolated|the nearer map node|covering plan|polished)', res.message)
            k = m.group(1) if m else 'node (cached)'
            out['kinds'][k] = out['kinds'].get(k, 0) + 1
            if log and i % 100 == 0:
                log(f'[bench] {i}/{n}: {rpm:g} rpm {d}: {1e3 * dt:.2f} ms')
        time.sleep(5.0)             # the queued polishes finish
        for rpm, d in asked:        # the same speeds again: answered from the cache (polished) or the memo
            dt, res = call(rpm, d)
            if res is not None and res.code == 0:
                out['again'].append(dt)
    finally:
        ros.close()
        out['node_exit'] = proc.stop()
    return out


def print_node_latency(lat, lo, hi):
    t = lat['times']
    print(f'\nload average before: {lat.get("load", "?")}')
    print(f'served latency through the planner node ({len(t)} random speeds in [{lo:g}, {hi:g}] rpm, client '
          'round trip in another process, wall clock):')
    if t:
        print(f'  median {1e3 * statistics.median(t):.2f} ms   p95 {1e3 * pct(t, 95):.2f} ms   '
              f'p99 {1e3 * pct(t, 99):.2f} ms   max {1e3 * max(t):.2f} ms')
    print('  served as: ' + ', '.join(f'{k} {v}' for k, v in sorted(lat['kinds'].items()))
          + f'; provisional {lat["provisional"]}')
    a = lat['again']
    if a:
        print(f'  the same speeds asked again ({len(a)}; polished or remembered): median '
              f'{1e3 * statistics.median(a):.2f} ms   p95 {1e3 * pct(a, 95):.2f} ms   p99 {1e3 * pct(a, 99):.2f} ms'
              f'   max {1e3 * max(a):.2f} ms')
    for e in lat['errors'][:20]:
        print(f'  error: {e}')
    print(f'  node exit code after SIGINT: {lat.get("node_exit")}')


def served_table(svc, lo, hi, budget, step=250.0, offset=62.5, direction='open'):
    """Per speed (lo..hi every ``step``, and the same + ``offset``: off the map nodes): the served plan's
    loss (what the node answers at once: a node, or the in-between plan before its polish), the
    reference's (the collocation optimum of that exact problem, solved here if not cached), the loss
    of Nelder–Mead at that exact speed (a map node's own entry; off the nodes a Nelder–Mead of
    ``budget`` warm-started from the served shape) and the gaps to the reference."""
    n = int(round((hi - lo) / step))
    speeds = [lo + k * step for k in range(n + 1)] + [lo + k * step + offset for k in range(n)]
    rows = []
    for rpm in sorted(speeds):
        job = svc.resolve(PlanRequest(rpm, 'intake', direction))
        s = svc.instant(job)
        row = {'rpm': rpm, 'node': rpm in set(svc.map.nodes.tolist())}
        if s is None:
            rows.append({**row, 'served': math.nan, 'note': 'nothing served'})
            continue
        try:
            served = svc.serve(job, s)
        except PlannerError as e:
            rows.append({**row, 'served': math.nan, 'note': f'code {e.code}: {e}'})
            continue
        loss = served.metrics['ohmic_loss']
        ref = svc.yardstick.loss(job.problem)
        note = served.solved.note or ('map node' if s.from_cache else 'solved')
        if s.from_cache and not served.solved.note:
            nm = loss                                        # the node's own Nelder–Mead entry
        else:
            x0 = served.solved.plan.extra.get('x')
            if x0 is None:
                x0 = svc.map.node(job.problem, svc.map.bracket(rpm)[1]).x
            nm, _ = exact_loss(svc, job, x0, budget)
        rows.append({**row, 'served': loss, 'reference': ref, 'nelder_mead': nm, 'gap': loss / ref - 1.0,
                     'nm_gap': nm / ref - 1.0, 'provisional': served.provisional,
                     'note': note.split(' (')[0].split(';')[0]})
    return rows


def print_served_table(rows):
    print('\nserved plan vs the reference (collocation optimum) and Nelder–Mead at that exact speed '
          '(intake opening; * = a map node):')
    print(f'{"rpm":>8}  {"served mJ":>10} {"ref mJ":>10} {"NM mJ":>10} {"served/ref":>10} {"NM/ref":>8}  served as')
    for r in rows:
        print(f'{r["rpm"]:8.1f}{"*" if r["node"] else " "} {1e3 * r["served"]:10.4f} '
              f'{1e3 * r.get("reference", math.nan):10.4f} {1e3 * r.get("nelder_mead", math.nan):10.4f} '
              f'{1 + r.get("gap", math.nan):10.4f} {1 + r.get("nm_gap", math.nan):8.4f}  {r["note"]}')
    for label, sel in (('at the 27 speeds', lambda r: r['rpm'] % 250 == 0), ('off the nodes', lambda r: not r['node'])):
        g = [r['gap'] for r in rows if sel(r) and math.isfinite(r.get('gap', math.nan))]
        if g:
            print(f'{label}: served/ref worst {1 + max(g):.4f}, median {1 + statistics.median(g):.4f}, '
                  f'{sum(x > 0.01 for x in g)}/{len(g)} above 1.01')
    g = [r['nm_gap'] for r in rows if r['node'] and math.isfinite(r.get('nm_gap', math.nan))]
    if g:
        print(f'NM at the map nodes: NM/ref worst {1 + max(g):.4f}, {sum(x > 0.005 for x in g)}/{len(g)} above 1.005')


def main_map(argv):
    """Modes map and latency: build the dense map as the node does (cold in a fresh cache folder, or
    what --cache-dir holds), then (map) the served in-between plans against exact-speed solves and
    the loss of a plan run below its speed (the driver's deadband), or (latency) served latency."""
    from ctamd_planner.dense_map import MapConfig
    ap = argparse.ArgumentParser(prog='bench_planner.py map', description=main_map.__doc__)
    ap.add_argument('mode', choices=('map', 'latency', 'node-latency', 'table'))
    ap.add_argument('--min-rpm', type=float, default=500.0)
    ap.add_argument('--max-rpm', type=float, default=7000.0)
    ap.add_argument('--step-rpm', type=float, default=250.0)
    ap.add_argument('--workers', type=int, default=2, help='solve workers = continuation chains per direction')
    ap.add_argument('--max-evaluations', type=int, default=15000, help='Nelder–Mead budget of a node')
    ap.add_argument('--exact-evaluations', type=int, default=6000,
                    help='budget of the exact-speed Nelder–Mead each served plan is compared with')
    ap.add_argument('--cache-dir', default='', help='cache folder (default: a fresh temporary one: a cold build)')
    ap.add_argument('--requests', type=int, default=1000, help='random speeds timed (latency)')
    ap.add_argument('--directions', nargs='+', default=['open', 'close'])
    ap.add_argument('--deadband-speeds', type=float, nargs='*', default=[3000.0, 4000.0, 5000.0, 6000.0, 7000.0])
    ap.add_argument('--deadband-fractions', type=float, nargs='*', default=[0.001, 0.002, 0.005, 0.01, 0.02])
    ap.add_argument('--refine', action='store_true',
                    help='build with map.refine (every interval midpoint polished into a node, halving the '
                         'spacing); then measure at 1/4 and 3/4 of each interval (the new intervals\' midpoints)')
    ap.add_argument('--quiet', action='store_true', help="no planner log lines")
    ap.add_argument('--node-param', action='append', default=[], metavar='NAME:=VALUE',
                    help='node-latency: a planner node parameter (repeatable), e.g. map.polish:=false')
    ap.add_argument('--json', help='write the rows here')
    a = ap.parse_args(argv)
    cache_dir = a.cache_dir or tempfile.mkdtemp(prefix='ctamd_bench_map_')
    mc = MapConfig(a.min_rpm, a.max_rpm, a.step_rpm, polish=False, chains=a.workers, refine=a.refine)
    svc, sched = map_service(cache_dir, mc, a.max_evaluations,
                             log=None if a.quiet else (lambda m: print(f'[planner] {m}', flush=True)))
    out = {}
    try:
        wall = build_map(svc, sched, a.quiet)
    finally:
        sched.shutdown()
    nodes = len(svc.map.nodes)
    print(f'\ndense map {a.min_rpm:g}..{a.max_rpm:g} rpm every {a.step_rpm:g} rpm: {nodes} nodes x 2 directions, '
          f'built in {wall:.1f} s ({a.workers} workers; cache {cache_dir}; {"warm" if a.cache_dir else "cold"})')
    out['build_wall'] = wall
    if a.mode == 'node-latency':
        lat = node_latency(cache_dir, mc, a.max_evaluations, a.requests, log=None if a.quiet else print,
                           node_params=a.node_param)
        print_node_latency(lat, a.min_rpm, a.max_rpm)
        out['node_latency'] = lat
    elif a.mode == 'table':
        rows = served_table(svc, a.min_rpm, a.max_rpm, a.exact_evaluations)
        print_served_table(rows)
        out['table'] = rows
    elif a.mode == 'latency':
        svc.serve(svc.resolve(PlanRequest(a.min_rpm, 'intake', 'open')), svc.instant(svc.resolve(
            PlanRequest(a.min_rpm, 'intake', 'open'))))       # warm-up (imports, first allocations)
        times, kinds = serve_latency(svc, a.requests, a.min_rpm, a.max_rpm)
        print(f'served latency of {len(times)} random speeds in [{a.min_rpm:g}, {a.max_rpm:g}] rpm (in-process: '
              f'resolve + map + sampling + final check): median {1e3 * statistics.median(times):.2f} ms, '
              f'p99 {1e3 * pct(times, 99):.2f} ms, max {1e3 * max(times):.2f} ms')
        print('  served as: ' + ', '.join(f'{k} {v}' for k, v in sorted(kinds.items())))
        out['latency'] = times
    else:
        fractions = (0.25, 0.5, 0.75)
        if a.refine:
            fractions = (0.25, 0.75)       # the build polished every midpoint into a node (map.refine)
        rows = interpolation_rows(svc, a.directions, fractions, budget=a.exact_evaluations)
        print('\nserved in-between plan vs a Nelder–Mead at that exact speed (warm-started from the upper node):')
        print(f'{"dir":>5} {"rpm":>7} {"served J":>10} {"exact J":>10} {"ratio":>7}  served as')
        for r in rows:
            print(f'{r["direction"]:>5} {r["rpm"]:7.1f} {r["served"]:10.5g} {r.get("exact", math.nan):10.5g} '
                  f'{r.get("ratio", math.nan):7.4f}  {r["note"]}')
        ratios = [r['ratio'] for r in rows if math.isfinite(r.get('ratio', math.nan))]
        if ratios:
            worst = max(rows, key=lambda r: r.get('ratio', -1))
            print(f'worst served/exact loss ratio {max(ratios):.4f} ({worst["direction"]} {worst["rpm"]:g} rpm), '
                  f'median {statistics.median(ratios):.4f}, {sum(x > 1.01 for x in ratios)}/{len(ratios)} above 1.01')
        db = deadband_rows(svc, a.deadband_speeds, a.deadband_fractions, budget=a.exact_evaluations)
        print('\ndeadband: the plan for n rpm run at n(1-f) (what the covering plan costs) over the exact plan '
              'there (opening):')
        print(f'{"rpm":>7} ' + ' '.join(f'{f:>8g}' for f in a.deadband_fractions))
        for n in a.deadband_speeds:
            print(f'{n:7.0f} ' + ' '.join(f'{r["ratio"]:8.4f}' for r in db if r['rpm'] == n))
        out.update(rows=rows, deadband=db)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1, default=float))
    return 0
# -- solver timing -------------------------------------------------------------------------------
def solve_timing(suite, grid, direction, budget, gas_force=0.0, repeats=3, log=print, yardstick='collocation'):
    from ctamd_planner.optimiser import nelder_mead
    from ctamd_planner.phase_plane import PhaseGrid, Problem
    from ctamd_planner.collocation import collocation_optimum
    from ctamd_planner.reference import reference_optimum
    kind = 'exhaust' if gas_force > 0 else 'intake'
    rows, prev = [], None
    for rpm in sorted(grid, reverse=True):
        g = PhaseGrid(Problem(suite, rpm, direction, kind, gas_force_peak=gas_force))
        walls, cpus = [], []
        for _ in range(repeats):
            w0, c0 = time.perf_counter(), time.process_time()
            r = nelder_mead(g, max_evaluations=budget)
            walls.append(time.perf_counter() - w0)
            cpus.append(time.process_time() - c0)
        row = {'rpm': rpm, 'cold_wall': statistics.median(walls), 'cold_cpu': statistics.median(cpus),
               'cold_evals': r.evaluations, 'cold_loss': r.profile.loss, 'feasible': r.profile.feasible}
        if prev is not None:
            w0 = time.perf_counter()
            rw = nelder_mead(g, x0=prev, max_evaluations=budget)
            row.update(warm_wall=time.perf_counter() - w0, warm_evals=rw.evaluations, warm_loss=rw.profile.loss)
        best = min((x for x in (r, rw if prev is not None else None) if x is not None and x.profile.feasible),
                   key=lambda x: x.profile.loss, default=r)
        prev = best.x
        if yardstick == 'collocation':
            ref = collocation_optimum(g, starts=[best.current], time_limit=300.0)
            ok = ref.success and ref.profile is not None and ref.profile.feasible
        else:
            ref = reference_optimum(g, starts=[])
            ok = ref.success and ref.profile.feasible
        row['reference'] = ref.profile.loss if ok else float('nan')
        row['gap'] = best.profile.loss / row['reference'] - 1.0
        log(f'[bench] {rpm:g} rpm: cold {row["cold_wall"]:.2f} s {r.evaluations} evals {r.profile.loss:.5g} J')
        rows.append(row)
    return sorted(rows, key=lambda r: r['rpm'])


def print_timing(rows, direction, budget, gas_force):
    gas = f', exhaust against {gas_force:g} N' if gas_force > 0 else ''
    print(f'\nNelder–Mead solves, {direction}ing{gas}, budget {budget} (cold: median of 3; warm: from the next '
          'faster speed); reference: the collocation optimum (--yardstick reference: SLSQP, I = 0 past the hump)')
    fmt = '{:>6} {:>10} {:>9} {:>8} {:>10} {:>10} {:>8} {:>10} {:>10} {:>7}'
    print(fmt.format('rpm', 'cold wall', 'cold cpu', 'evals', 'loss J', 'warm wall', 'evals', 'warm J',
                     'ref J', 'gap %'))

    def f(v, spec):
        return format(v, spec) if isinstance(v, (int, float)) and math.isfinite(v) else '-'
    for r in rows:
        print(fmt.format(f(r['rpm'], '.0f'), f(r['cold_wall'], '.3f'), f(r['cold_cpu'], '.3f'),
                         f(r['cold_evals'], 'd'), f(r['cold_loss'], '.5f'), f(r.get('warm_wall'), '.3f'),
                         f(r.get('warm_evals'), 'd'), f(r.get('warm_loss'), '.5f'), f(r['reference'], '.5f'),
                         f(100 * r['gap'], '.2f')))
    for k in ('cold_wall', 'warm_wall'):
        v = [r[k] for r in rows if k in r]
        if v:
            print(f'  median {k}: {statistics.median(v):.3f} s')


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in ('map', 'latency', 'node-latency', 'table'):
        return main_map(argv)
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--grid', type=float, nargs='+', default=[1500.0, 2000.0, 3000.0, 4000.0, 5000.0, 6000.0])
    ap.add_argument('--direction', choices=('open', 'close'), default='open')
    ap.add_argument('--gas-force', type=float, default=0.0,
                    help='N: plan exhaust openings against this gas force (peak; decay from the request default)')
    ap.add_argument('--max-evaluations', type=int, default=15000, help='Nelder–Mead budget (table and node)')
    ap.add_argument('--reference-time-limit', type=float, default=600.0, help='s per reference solve')
    ap.add_argument('--model-file', default='', help="model YAML ('' = ctamd_model defaults)")
    ap.add_argument('--cache-dir', default='', help='cache folder (default: a fresh temporary one)')
    ap.add_argument('--cached', type=int, default=200, help='cached requests timed')
    ap.add_argument('--uncached', type=int, default=5, help='uncached requests timed (each a solve)')
    ap.add_argument('--skip-latency', action='store_true')
    ap.add_argument('--json', help='write the rows and latencies here')
    ap.add_argument('--solves', action='store_true', help='solver timing and gaps only (no service, no node)')
    ap.add_argument('--yardstick', choices=('collocation', 'reference'), default='collocation',
                    help='--solves: the optimum the gap is measured to')
    a = ap.parse_args(argv)

    suite = SuiteParams.from_yaml(a.model_file) if a.model_file else SuiteParams()
    if a.solves:
        rows = solve_timing(suite, a.grid, a.direction, a.max_evaluations, a.gas_force, yardstick=a.yardstick)
        print_timing(rows, a.direction, a.max_evaluations, a.gas_force)
        if a.json:
            Path(a.json).write_text(json.dumps({'solves': rows}, indent=1, default=float))
        return 0
    cache_dir = a.cache_dir or tempfile.mkdtemp(prefix='ctamd_bench_planner_')
    cfg = ServiceConfig(max_evaluations=a.max_evaluations, reference_time_limit=a.reference_time_limit,
                        solve_time_limit=36000.0)
    svc = PlannerService(suite, PlanCache(cache_dir), cfg, log=lambda m: print(f'[planner] {m}', flush=True))
    t0 = time.perf_counter()
    if a.gas_force > 0 and a.direction != 'open':
        ap.error('a gas force acts on exhaust opening only (--direction open)')
    rows = solve_rows(svc, a.grid, a.direction, gas_force=a.gas_force)
    print(f'[bench] table solved in {time.perf_counter() - t0:.0f} s (cache {cache_dir})')
    print_table(rows, a.direction, a.max_evaluations, a.gas_force)
    lat = None
    if not a.skip_latency:
        lat = measure_latency(cache_dir, sorted(a.grid), a.max_evaluations, a.cached, a.uncached, a.direction,
                              a.model_file)
        print_latency(lat)
    if a.json:
        Path(a.json).write_text(json.dumps({'rows': rows, 'latency': lat}, indent=1, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())
