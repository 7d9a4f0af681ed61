#!/usr/bin/env python3
"""Benchmark the planner's optimisers against the yardstick (the collocation optimum).

    source scripts/env.sh
    python scripts/bench_reference.py                         # 500–7000 rpm every 500, closings, gas
    python scripts/bench_reference.py --speeds 6000 3000 --repeat 5 --max-evaluations 6000

Per opening speed: the loss of the collocation optimum (CasADi + IPOPT, every
grid node free: ctamd_planner.collocation), of the SLSQP reference (80 nodes,
I = 0 past the far hump and the hump crossed at exactly hump_velocity: a subset
problem) and of Nelder–Mead (the planner's optimiser, warm-started from the
previous speed as the service does), their gaps to the collocation optimum and
the median wall times over --repeat solves (collocation: from the generic start
alone, and from NM + generic as the yardstick runs it).  Then the closing at
6000/5000/4000 rpm (collocation and SLSQP, against the opening) and the exhaust
opening at 6000 rpm with a 150 N gas force.  Losses are PhaseGrid.evaluate's of
each method's current (the same discrete problem).
"""
from __future__ import annotations

import argparse
import statistics
import time

from ctamd_model import SuiteParams
from ctamd_planner.collocation import collocation_optimum
from ctamd_planner.optimiser import nelder_mead
from ctamd_planner.phase_plane import PhaseGrid, Problem
from ctamd_planner.reference import reference_optimum


def timed(f, repeat):
    walls, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        walls.append(time.perf_counter() - t0)
    return out, statistics.median(walls)


def loss(r):
    return r.profile.loss if r is not None and r.profile is not None and r.profile.feasible else float('nan')


def row(prob, repeat, budget, x0=None, log=print):
    g = PhaseGrid(prob)
    nm, t_nm = timed(lambda: nelder_mead(g, x0=x0, max_evaluations=budget), 1)
    col_gen, t_gen = timed(lambda: collocation_optimum(g), repeat)
    col, t_col = timed(lambda: collocation_optimum(g, starts=[nm.current]), repeat)
    best = min(loss(col), loss(col_gen))
    ref, t_ref = timed(lambda: reference_optimum(g, starts=[nm.current]), 1)
    gap = lambda r: loss(r) / best - 1.0        # noqa: E731
    log(f'{prob.rpm:6.0f} {prob.direction:5s} {prob.gas_force_peak:5.0f} | {best:10.6g} {loss(ref):10.6g} '
        f'{loss(nm):10.6g} | {100 * gap(ref):+7.2f} {100 * gap(nm):+7.2f} | {t_gen:6.2f} {t_col:6.2f} {t_ref:6.2f} '
        f'{t_nm:6.1f} | {nm.evaluations:6d}')
    return nm, best


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--speeds', type=float, nargs='*', default=[float(r) for r in range(7000, 0, -500)])
    ap.add_argument('--closing', type=float, nargs='*', default=[6000.0, 5000.0, 4000.0])
    ap.add_argument('--gas-force', type=float, default=150.0)
    ap.add_argument('--repeat', type=int, default=3, help='collocation solves per speed for the median wall time')
    ap.add_argument('--max-evaluations', type=int, default=15000, help='Nelder–Mead budget')
    ap.add_argument('--time-margin', type=float, default=Problem.time_margin, help="default: the planner's")
    a = ap.parse_args()
    suite = SuiteParams()
    mk = lambda rpm, d='open', **kw: Problem(suite, rpm, d, time_margin=a.time_margin, **kw)   # noqa: E731
    print('   rpm dir     gas | collocation      SLSQP         NM |  SLSQP%    NM% | col(g) col(nm) SLSQP     NM |  NM ev')
    print('                 N |          J          J          J |  gap     gap   |  s      s      s       s   |')
    opening, x0 = {}, None
    for rpm in sorted(a.speeds, reverse=True):
        nm, best = row(mk(rpm), a.repeat, a.max_evaluations, x0)
        opening[rpm], x0 = best, (nm.x if nm.profile is not None and nm.profile.feasible else x0)
    for rpm in a.closing:
        _, best = row(mk(rpm, 'close'), a.repeat, a.max_evaluations)
        if rpm in opening:
            print(f'        closing/opening collocation − 1 at {rpm:g} rpm: {best / opening[rpm] - 1:+.2e}')
    if a.gas_force > 0:
        row(mk(6000.0, valve_kind='exhaust', gas_force_peak=a.gas_force), a.repeat, a.max_evaluations)


if __name__ == '__main__':
    main()
