"""The yardstick: every plan's loss against the collocation optimum of the same problem.

API
---
``Yardstick(cache=None, time_limit=60.0, log=None)``
    ``cache``: a :class:`~ctamd_planner.cache.PlanCache` (None: memory only).  The
    reference of a problem is solved once and stored as that cache's entry of
    method ``'collocation'`` (family = planner version + Problem.key(), file per
    speed, like every other entry), so a second process, map build or planner
    node finds it on disk.

``Yardstick.reference(prob, starts=()) -> Entry``
    The cached entry, else a collocation solve (collocation.collocation_optimum)
    from ``starts`` (current arrays on the problem's grid), the cached
    Nelder–Mead current of the problem if any, and the generic start; stored
    whatever the outcome (``ok``: a current PhaseGrid.evaluate finds feasible,
    ``solver_failed``: none found).  Its loss is the evaluated loss.

``Yardstick.cached(prob) -> Entry | None``
    The stored entry only, never a solve (for the serving path).

``Yardstick.gap(prob, loss, solve=True) -> float``
    ``loss / reference_loss − 1`` (NaN when the reference has no feasible
    solution, or when ``solve`` is False and none is stored).  Compare losses of
    the same discrete problem: the loss of ``PhaseGrid(prob).evaluate(current)``.

``gap(prob, loss, cache=None)``
    The same with a module-level Yardstick on ``cache`` (default: memory only).
"""
from __future__ import annotations

import math
import threading
from typing import Callable

import numpy as np

from .cache import Entry, PlanCache
from .collocation import collocation_optimum
from .phase_plane import PhaseGrid, Problem

METHOD = 'collocation'


class Yardstick:
    def __init__(self, cache: PlanCache | None = None, time_limit: float = 60.0,
                 log: Callable[[str], None] | None = None,
                 grid: Callable[[Problem], PhaseGrid] = PhaseGrid):
        self.cache = cache if cache is not None else PlanCache(None)
        self.time_limit = float(time_limit)
        self.log = log or (lambda _m: None)
        self.grid = grid
        self._locks: dict[str, threading.Lock] = {}
        self._guard = threading.Lock()

    def _lock(self, prob: Problem) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(self.cache.key(prob, METHOD), threading.Lock())

    def cached(self, prob: Problem) -> Entry | None:
        return self.cache.get(prob, METHOD)

    def reference(self, prob: Problem, starts=(), time_limit: float | None = None) -> Entry:
        with self._lock(prob):
            e = self.cached(prob)
            if e is not None:
                return e
            g = self.grid(prob)
            inits = [np.asarray(s, dtype=float) for s in starts if s is not None and np.shape(s) == g.theta.shape]
            nm = self.cache.get(prob, 'nelder_mead')
            if nm is not None and nm.current is not None and nm.current.shape == g.theta.shape:
                inits.append(nm.current)
            r = collocation_optimum(g, starts=inits, time_limit=self.time_limit if time_limit is None else time_limit)
            loss = float(r.profile.loss) if r.success else float('nan')
            e = Entry(prob.rpm, METHOD, 'ok' if r.success else 'solver_failed', r.current, None, loss,
                      r.solves, float(r.wall_time), 0)
            if not r.success:
                e.limit = r.profile.worst()[0] if r.profile is not None else 'unknown'
                e.message = f'the collocation reference found no feasible plan: {r.message}'
            self.log(f'collocation {prob.direction} @ {prob.rpm:g} rpm: {e.status} {loss:.6g} J, '
                     f'{r.wall_time:.2f} s ({r.message})')
            self.cache.put(prob, METHOD, e)
            return e

    def loss(self, prob: Problem, solve: bool = True) -> float:
        e = self.reference(prob) if solve else self.cached(prob)
        return float(e.loss) if e is not None and e.status == 'ok' else float('nan')

    def gap(self, prob: Problem, loss: float, solve: bool = True) -> float:
        ref = self.loss(prob, solve)
        if not (math.isfinite(ref) and ref > 0 and math.isfinite(loss)):
            return float('nan')
        return float(loss / ref - 1.0)


_default: dict[int, Yardstick] = {}


def gap(prob: Problem, loss: float, cache: PlanCache | None = None) -> float:
    """``loss / reference_loss − 1`` with a shared Yardstick on ``cache`` (see the module docstring)."""
    ys = _default.get(id(cache))
    if ys is None:
        ys = _default[id(cache)] = Yardstick(cache)
    return ys.gap(prob, loss)
