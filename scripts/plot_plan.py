#!/usr/bin/env python3
"""Plot a planned CTAMD valve transition, optimised beside the cubic baseline.

    source scripts/env.sh
    python scripts/plot_plan.py --rpm 6000 --out plots/
    python scripts/plot_plan.py --rpm 3000 --direction close --method reference --out plots/

Writes into --out:
  overview_<rpm>_<direction>.png   4 rows (lift, velocity, current, voltage) x 2 columns
                                   (optimised | baseline), shared axes per row;
  lift_/velocity_/current_/voltage_<rpm>_<direction>.png   each quantity, both plans overlaid,
                                   with the 5 %/95 % lift marks, the current limit and the bus voltage.

The optimised plan is made by ctamd_planner.service exactly as the node makes it
(and cached in --cache-dir, default the node's ~/.cache/ctamd_planner, so a
second plot is instant); both plans are sampled at --rate.  Matplotlib Agg.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
for pkg in ('ctamd_planner', 'ctamd_model'):
    p = str(REPO / 'ros_ws' / 'src' / pkg)
    if p not in sys.path:
        sys.path.append(p)

import matplotlib  # noqa: E402

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402

from ctamd_model import SuiteParams  # noqa: E402
from ctamd_planner.cache import PlanCache, default_cache_dir  # noqa: E402
from ctamd_planner.service import PlannerService, PlanRequest, ServiceConfig  # noqa: E402

QUANTITIES = (  # key, label, scale, file stem
    ('lift', 'lift [mm]', 1e3, 'lift'),
    ('velocity', 'valve velocity [m/s]', 1.0, 'velocity'),
    ('current', 'current [A]', 1.0, 'current'),
    ('voltage', 'coil voltage [V]', 1.0, 'voltage'),
)


def series(served, suite):
    s = served.samples
    return {'t': s['time'] * 1e3, 'lift': s['lift'], 'velocity': suite.actuator.r * s['omega_m'],
            'current': s['current'], 'voltage': s['voltage']}


def label(served):
    m = served.metrics
    return (f'{served.solved.method}: {m["ohmic_loss"]:.3f} J, 5-95 % {m["t_5_95"] * 1e3:.2f} ms, '
            f'{m["switches_needed"]} switch{"es" if m["switches_needed"] > 1 else ""}')


def decorate(ax, key, suite, prob):
    a, dr = suite.actuator, suite.drive
    if key == 'lift':
        for f in (0.05, 0.95):
            ax.axhline(1e3 * f * a.full_lift, color='0.6', lw=0.8, ls=':')
    elif key == 'current':
        for v in (-dr.current_limit, dr.current_limit):
            ax.axhline(v, color='tab:red', lw=0.8, ls='--')
    elif key == 'voltage':
        lo, hi = prob.voltage_bounds
        for v in (lo, hi):
            ax.axhline(v, color='tab:red', lw=0.8, ls='--')
    elif key == 'velocity':
        for v in (-suite.limits.landing_velocity_max, suite.limits.landing_velocity_max):
            ax.axhline(v, color='0.6', lw=0.8, ls=':')
    ax.grid(True, alpha=0.3)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--rpm', type=float, required=True)
    ap.add_argument('--out', required=True, help='output folder')
    ap.add_argument('--direction', choices=('open', 'close'), default='open')
    ap.add_argument('--kind', choices=('intake', 'exhaust'), default='intake')
    ap.add_argument('--method', choices=('nelder_mead', 'reference'), default='nelder_mead')
    ap.add_argument('--rate', type=float, default=20000.0, help='sample rate, Hz')
    ap.add_argument('--max-evaluations', type=int, default=15000)
    ap.add_argument('--model-file', default='')
    ap.add_argument('--cache-dir', default=str(default_cache_dir()))
    a = ap.parse_args(argv)

    suite = SuiteParams.from_yaml(a.model_file) if a.model_file else SuiteParams()
    svc = PlannerService(suite, PlanCache(a.cache_dir or None), ServiceConfig(max_evaluations=a.max_evaluations),
                         log=lambda m: print(f'[planner] {m}', flush=True))
    req = dict(engine_speed_rpm=a.rpm, valve_kind=a.kind, direction=a.direction, sample_rate_hz=a.rate)
    opt = svc.plan(PlanRequest(method=a.method, **req))
    base = svc.plan(PlanRequest(method='baseline', **req))
    prob = opt.job.problem
    so, sb = series(opt, suite), series(base, suite)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = f'{a.rpm:g}_{a.direction}'
    title = (f'{a.kind} {a.direction}, {a.rpm:g} rpm (5-95 % limit {prob.t_5_95_limit * 1e3:.2f} ms, '
             f'window {prob.total_time_limit * 1e3:.2f} ms)')

    fig, axes = plt.subplots(4, 2, figsize=(12, 11), sharex=True, sharey='row')
    for j, (srs, served, color) in enumerate(((so, opt, 'tab:blue'), (sb, base, 'tab:orange'))):
        axes[0, j].set_title(label(served), fontsize=9)
        for i, (key, ylabel, scale, _) in enumerate(QUANTITIES):
            ax = axes[i, j]
            ax.plot(srs['t'], scale * srs[key], color=color, lw=1.4)
            decorate(ax, key, suite, prob)
            if j == 0:
                ax.set_ylabel(ylabel)
        axes[-1, j].set_xlabel('time from leaving the contact [ms]')
    fig.suptitle(title)
    fig.tight_layout()
    files = [out / f'overview_{tag}.png']
    fig.savefig(files[0], dpi=120)
    plt.close(fig)

    for key, ylabel, scale, stem in QUANTITIES:
        fig, ax = plt.subplots(figsize=(8, 4.5))
        ax.plot(so['t'], scale * so[key], color='tab:blue', lw=1.6, label=label(opt))
        ax.plot(sb['t'], scale * sb[key], color='tab:orange', lw=1.2, ls='--', label=label(base))
        decorate(ax, key, suite, prob)
        ax.set_xlabel('time from leaving the contact [ms]')
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        f = out / f'{stem}_{tag}.png'
        fig.savefig(f, dpi=120)
        plt.close(fig)
        files.append(f)
    print(f'optimised: {opt.message}')
    print(f'baseline:  {base.message}')
    for f in files:
        print(f'wrote {f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
