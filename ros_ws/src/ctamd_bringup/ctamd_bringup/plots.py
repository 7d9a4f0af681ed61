"""PNG plots of analysed runs (matplotlib, Agg backend: no screen needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .analysis import BAND_EDGES, Run, energy_series, full_rate_segments, valve_kind  # noqa: E402

COLOURS = {'intake': 'tab:blue', 'exhaust': 'tab:red'}


def crank_of(run: Run, t):
    """Crank angle (deg, 0..720) at times t, from the unwrapped engine state."""
    unwrapped = np.unwrap(run.crank, period=720.0)
    return np.mod(np.interp(t, run.engine_t, unwrapped), 720.0)


def cycle_window(run: Run, rpm: float | None = None):
    """Index slice of the last complete engine cycle (at ``rpm`` if given)."""
    unwrapped = np.unwrap(run.crank, period=720.0)
    if rpm is not None:
        near = np.nonzero(np.abs(run.speed - rpm) < 0.02 * rpm)[0]
        if near.size:
            unwrapped = unwrapped[: near[-1] + 1]
    end_angle = unwrapped[-1] // 720 * 720
    if end_angle < 720:
        t0, t1 = run.engine_t[0], run.engine_t[-1]
    else:
        t1 = np.interp(end_angle, unwrapped, run.engine_t[: len(unwrapped)])
        t0 = np.interp(end_angle - 720, unwrapped, run.engine_t[: len(unwrapped)])
    return np.nonzero((run.t >= t0) & (run.t <= t1))[0]


def plot_lift_vs_crank(run: Run, out: Path, speeds=()) -> Path:
    speeds = list(speeds) or [None]
    fig, axes = plt.subplots(len(speeds), 1, figsize=(10, 2.6 * len(speeds) + 0.6), squeeze=False, sharex=True)
    for ax, rpm in zip(axes[:, 0], speeds):
        idx = cycle_window(run, rpm)
        ang = crank_of(run, run.t[idx])
        order = np.argsort(ang)
        for j, name in enumerate(run.valves):
            ax.plot(ang[order], 1e3 * run.lift[idx[order], j], lw=0.8, color=COLOURS[valve_kind(name)], alpha=0.8)
        ax.set_ylabel('lift [mm]')
        ax.set_title(f'all {len(run.valves)} valves' + (f' at {rpm:.0f} rpm' if rpm else ''), fontsize=10)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel('crank angle [deg]')
    axes[-1, 0].set_xlim(0, 720)
    axes[0, 0].plot([], [], color=COLOURS['intake'], label='intake')
    axes[0, 0].plot([], [], color=COLOURS['exhaust'], label='exhaust')
    axes[0, 0].legend(loc='upper right', fontsize=8)
    return _save(fig, out)


def plot_traces(run: Run, out: Path, valve: int = 0, rpm: float | None = None) -> Path:
    idx = cycle_window(run, rpm)
    t = 1e3 * (run.t[idx] - run.t[idx[0]])
    fig, ax = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    ax[0].plot(t, 1e3 * run.lift[idx, valve], color='k')
    ax[0].set_ylabel('lift [mm]')
    ax[1].plot(t, run.current[idx, valve], color='tab:purple')
    ax[1].set_ylabel('current [A]')
    ax[2].plot(t, run.voltage[idx, valve], color='tab:green')
    ax[2].set_ylabel('voltage [V]')
    ax[2].set_xlabel('time in cycle [ms]')
    ax[0].set_title(f'{run.valves[valve]}' + (f' at {rpm:.0f} rpm' if rpm else ''), fontsize=10)
    for a in ax:
        a.grid(alpha=0.3)
    return _save(fig, out)


def plot_energy_vs_speed(summaries: dict, out: Path) -> Path:
    """summaries: label → summary rows (analysis.summary)."""
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for label, rows in summaries.items():
        rpm = [r['speed_rpm'] for r in rows]
        ax[0].plot(rpm, [r['ohmic_open_mJ'] for r in rows], 'o-', label=f'{label}: opening')
        ax[0].plot(rpm, [r['ohmic_close_mJ'] for r in rows], 's--', label=f'{label}: closing')
        ax[1].plot(rpm, [r['power_engine_W'] for r in rows], 'o-', label=label)
    ax[0].set_ylabel('ohmic loss per transition [mJ]')
    ax[1].set_ylabel('mean ohmic power, whole engine [W]')
    for a in ax:
        a.set_xlabel('engine speed [rpm]')
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    return _save(fig, out)


def plot_transition_compare(runs: dict, out: Path, valve: int = 0, rpm: float | None = None) -> Path:
    """The first opening of ``valve`` in the chosen cycle, one line per run."""
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for label, run in runs.items():
        idx = cycle_window(run, rpm)
        seated = run.seated[idx, valve]
        leave = np.nonzero(seated[:-1] & ~seated[1:])[0]
        if not leave.size:
            continue
        k0 = idx[max(leave[0] - 80, 0)]
        k = np.arange(k0, min(k0 + 240, len(run.t)))
        t = 1e3 * (run.t[k] - run.t[idx[leave[0]]])
        ax[0].plot(t, 1e3 * run.lift[k, valve], label=label)
        ax[1].plot(t, run.current[k, valve], label=label)
        ax[2].plot(t, run.voltage[k, valve], label=label)
    for a, lab in zip(ax, ('lift [mm]', 'current [A]', 'voltage [V]')):
        a.set_ylabel(lab)
        a.grid(alpha=0.3)
    ax[0].legend(fontsize=8)
    ax[2].set_xlabel('time from leaving the seat [ms]')
    ax[0].set_title('opening transition' + (f' at {rpm:.0f} rpm' if rpm else ''), fontsize=10)
    return _save(fig, out)


def series_bin(t_end: float) -> float:
    """Power-bin width: about 150 bins over the run, at least 0.1 s (an engine cycle is ≤ 0.15 s)."""
    return max(t_end / 150.0, 0.1)


def _start(run: Run) -> float:
    return run.profile_start if run.profile_start == run.profile_start else 0.0


def plot_energy_vs_time(runs: dict, out: Path) -> Path:
    """runs: label → (Run, events).  Engine speed, cumulative electrical energy and mean power against the
    time since each run's profile began (so two runs line up)."""
    def end(run, events):
        last = run.engine_t[-1] if len(run.engine_t) else max((e.t_start for e in events), default=1.0)
        return float(last) - _start(run)
    t_end = max(end(r, ev) for r, ev in runs.values())
    bin_s = series_bin(t_end)
    fig, ax = plt.subplots(3, 1, figsize=(11, 7.5), sharex=True)
    peaks = []
    for label, (run, events) in runs.items():
        t0, _, cum, power = energy_series(events, t_end, bin_s, t0=_start(run))
        ends = np.minimum(t0 + bin_s, t_end)
        ax[0].plot(run.engine_t - _start(run), run.speed, lw=0.8, label=label)
        ax[1].plot(np.r_[0.0, ends], np.r_[0.0, cum], label=f'{label}: {cum[-1]:.3g} J')
        ax[2].stairs(power, np.r_[t0, ends[-1]], lw=0.9, label=f'{label}: mean {cum[-1] / t_end:.3g} W')
        peaks.append(cum[-1])
    if len(peaks) > 1 and min(peaks) > 0 and max(peaks) / min(peaks) > 20:     # one run dwarfs the other
        for a in ax[1:]:
            a.set_yscale('log')
    for edge in BAND_EDGES:
        ax[0].axhline(edge, color='0.7', lw=0.6, ls=':')
    ax[0].set_ylabel('engine speed [rpm]')
    ax[1].set_ylabel('electrical energy [J]\n(cumulative, from the supply)')
    ax[2].set_ylabel(f'mean power [W]\n(per {bin_s:.3g} s)')
    ax[2].set_xlabel('time since the trace began [s]')
    ax[0].set_title('valve train: energy and power over the drive cycle (all valves)', fontsize=10)
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc='upper left')
    return _save(fig, out)


def plot_windows(run: Run, out: Path, max_windows: int = 6) -> Path:
    """Lift and current of every valve in the first full-rate windows of a windowed recording."""
    segs = full_rate_segments(run.t)[:max_windows]
    fig, ax = plt.subplots(2, max(len(segs), 1), figsize=(3.2 * max(len(segs), 1) + 1, 5.5), squeeze=False,
                           sharey='row')
    for c, seg in enumerate(segs):
        t = 1e3 * (run.t[seg] - run.t[seg.start])
        for j, name in enumerate(run.valves):
            ax[0, c].plot(t, 1e3 * run.lift[seg, j], lw=0.7, color=COLOURS[valve_kind(name)], alpha=0.7)
            ax[1, c].plot(t, run.current[seg, j], lw=0.7, color=COLOURS[valve_kind(name)], alpha=0.7)
        rpm = float(np.interp(run.t[seg.start], run.engine_t, run.speed)) if len(run.engine_t) else float('nan')
        ax[0, c].set_title(f't = {run.t[seg.start]:.3f} s, {rpm:.0f} rpm', fontsize=9)
        ax[1, c].set_xlabel('time in window [ms]')
    ax[0, 0].set_ylabel('lift [mm]')
    ax[1, 0].set_ylabel('current [A]')
    for a in ax.flat:
        a.grid(alpha=0.3)
    return _save(fig, out)


def _save(fig, out: Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
