"""Plots of a plan map (matplotlib, Agg), written next to it."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .map_file import PlanMap


def _series(pm: PlanMap) -> dict:
    """(kind, direction, gas) → bus voltage → (rpm array, point list), speeds ascending."""
    out: dict = {}
    for p in pm.points:
        out.setdefault((p.kind, p.direction, p.gas_force), {}).setdefault(p.bus_voltage, []).append(p)
    for per_bus in out.values():
        for v, pts in per_bus.items():
            per_bus[v] = sorted(pts, key=lambda p: p.rpm)
    return out


def _name(key) -> str:
    kind, direction, gas = key
    return f'{kind}/{direction}' + (f', {gas:g} N gas' if gas else '')


def write_plots(pm: PlanMap, folder: str | Path) -> list[Path]:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    folder = Path(folder)
    series = _series(pm)
    buses = sorted({p.bus_voltage for p in pm.points})
    written = []
    title = f'{pm.meta.method}, model {pm.meta.model_digest}'

    # ohmic loss vs speed: one panel per bus voltage, one line per kind/direction/gas
    cols = min(len(buses), 3)
    rows = -(-len(buses) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 3.8 * rows + 0.5), squeeze=False, sharey=True)
    for ax in axes.flat[len(buses):]:
        ax.set_visible(False)
    for ax, v in zip(axes.flat, buses):
        for key, per_bus in series.items():
            pts = per_bus.get(v, [])
            ax.plot([p.rpm for p in pts], [1e3 * p.loss for p in pts], 'o-', ms=3, label=_name(key))
        ax.set_title(f'bus {v:g} V')
        ax.set_xlabel('engine speed [rpm]')
        ax.set_yscale('log')
        ax.grid(True, which='both', alpha=0.3)
    for row in axes:
        row[0].set_ylabel('ohmic loss per transition [mJ]')
    axes.flat[len(buses) - 1].legend(fontsize=8)
    fig.suptitle(f'ohmic loss vs speed ({title}; gaps: no plan)', fontsize=10)
    fig.tight_layout()
    written.append(_save(fig, folder / 'loss_vs_speed.png'))

    # heat map of ohmic loss over speed x bus voltage, one panel per kind/direction/gas
    keys = list(series)
    fig, axes = plt.subplots(1, len(keys), figsize=(5.5 * len(keys), 3.0 + 0.35 * len(buses)), squeeze=False)
    speeds = np.array(sorted({p.rpm for p in pm.points}))
    losses = [1e3 * p.loss for p in pm.points if p.status == 'ok' and math.isfinite(p.loss) and p.loss > 0]
    norm = LogNorm(min(losses), max(losses)) if losses and max(losses) > min(losses) else None
    for ax, key in zip(axes[0], keys):
        z = np.full((len(buses), speeds.size), np.nan)
        for j, v in enumerate(buses):
            for p in series[key].get(v, []):
                if p.status == 'ok':
                    z[j, np.searchsorted(speeds, p.rpm)] = 1e3 * p.loss
        # one equal row per bus voltage (they need not be evenly spaced)
        im = ax.pcolormesh(_edges(speeds), np.arange(len(buses) + 1) - 0.5, z, shading='flat', norm=norm,
                           cmap='viridis')
        ax.set_facecolor('0.85')
        ax.set_title(_name(key))
        ax.set_xlabel('engine speed [rpm]')
        ax.set_ylabel('bus voltage [V]')
        ax.set_yticks(range(len(buses)), [f'{v:g}' for v in buses])
        fig.colorbar(im, ax=ax, label='ohmic loss [mJ]')
    fig.suptitle(f'ohmic loss over speed and bus voltage\n({title}; grey: infeasible or failed)', fontsize=10)
    fig.tight_layout()
    written.append(_save(fig, folder / 'loss_heatmap.png'))

    # the gap to the reference vs speed
    if any(math.isfinite(p.gap) for p in pm.points):
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        for key, per_bus in series.items():
            for v, pts in per_bus.items():
                ax.plot([p.rpm for p in pts], [100 * p.gap for p in pts], 'o-', ms=3,
                        label=f'{_name(key)}, {v:g} V')
        ax.axhline(0.0, color='k', lw=0.8)
        ax.set_xlabel('engine speed [rpm]')
        ax.set_ylabel(f'{pm.meta.method} above {pm.meta.yardstick} [%]')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f'gap to the reference\n({title})', fontsize=10)
        fig.tight_layout()
        written.append(_save(fig, folder / 'gap_vs_speed.png'))
    return written


def _edges(c: np.ndarray) -> np.ndarray:
    """Cell edges around centres (a single centre gets a unit-relative cell)."""
    if c.size == 1:
        w = 0.05 * abs(c[0]) or 1.0
        return np.array([c[0] - w, c[0] + w])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    tmp = path.with_name('.' + path.name + '.tmp.png')
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
    return path
