"""The one cache of solved plans the test suites and benchmarks share, kept between runs.

Root: ``$CTAMD_TEST_CACHE``, else ``$XDG_CACHE_HOME/ctamd_tests`` (``~/.cache/ctamd_tests``).
Solving is what makes the suites slow; every key holds what a plan depends
on, so a changed model, request or planner never reuses an old plan:

- :func:`solved_plan` — a sampled Nelder–Mead plan (the fields of ctamd_driver's
  ``Plan.from_arrays``), one file per sha256 of the model digest, the request
  (speed, direction, valve kind, sample period, budget, gas force) and
  :func:`source_hash`, in :func:`plans_dir`.
- :func:`planner_cache` — a folder in the planner's own cache format
  (ctamd_planner.cache.PlanCache: entries keyed by model digest, problem and
  planner version), for the planner nodes the tests start; :func:`presolved`
  first solves a speed grid into it in-process, as the node would.

Writes are atomic (a temporary file, then ``os.replace``): concurrent runs share the folders.
"""
from __future__ import annotations

import hashlib
import os
import pickle
import tempfile
from pathlib import Path

_source_hash = None


def cache_root() -> Path:
    base = os.environ.get('CTAMD_TEST_CACHE')
    if not base:
        base = os.path.join(os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache'),
                            'ctamd_tests')
    return Path(base)


def plans_dir() -> Path:
    d = cache_root() / 'plans'
    d.mkdir(parents=True, exist_ok=True)
    return d


def planner_cache(name: str) -> Path:
    """A planner cache folder (PlanCache format) for one use, e.g. 'integration'."""
    d = cache_root() / 'planner' / name
    d.mkdir(parents=True, exist_ok=True)
    return d


def source_hash() -> str:
    """A hash of the sources a plan is computed from: ctamd_planner's and ctamd_model's modules."""
    global _source_hash
    if _source_hash is None:
        import ctamd_model
        import ctamd_planner
        h = hashlib.sha256()
        for pkg in (ctamd_planner, ctamd_model):
            for f in sorted(Path(pkg.__file__).resolve().parent.glob('*.py')):
                h.update(f.name.encode() + b'\0' + f.read_bytes())
        _source_hash = h.hexdigest()[:12]
    return _source_hash


def solved_plan(suite, rpm: float, direction: str, kind: str = 'intake', *, dt: float = 50e-6,
                max_evaluations: int = 20000, gas_force: float = 0.0, gas_decay: float = 3e-4,
                cache_dir: str | Path | None = None) -> dict:
    """The planner's Nelder–Mead plan sampled every ``dt``, as ``Plan.from_arrays`` keywords.

    A gas force (exhaust opening) is planned against when > 0.  ``cache_dir``:
    where solved plans are kept (:func:`plans_dir`); None solves without keeping.
    """
    gas = (gas_force, gas_decay) if gas_force > 0 else ()
    key = hashlib.sha256(repr((suite.digest(), rpm, direction, kind, dt, max_evaluations,
                               source_hash()) + gas).encode()).hexdigest()[:20]
    path = Path(cache_dir) / f'{key}.pkl' if cache_dir else None
    if path is not None and path.exists():
        d = pickle.loads(path.read_bytes())
    else:
        d = _solve(suite, rpm, direction, kind, dt, max_evaluations, gas)
        if path is not None:
            _write_atomic(path, pickle.dumps(d))
    d = dict(d)
    d.pop('feasible', None)
    return d


def _solve(suite, rpm, direction, kind, dt, max_evaluations, gas) -> dict:
    from ctamd_planner.optimiser import nelder_mead
    from ctamd_planner.phase_plane import PhaseGrid, Problem
    from ctamd_planner.plan import plan_from_profile
    prob = Problem(suite, float(rpm), direction, kind,
                   **({'gas_force_peak': gas[0], 'gas_force_decay': gas[1]} if gas else {}))
    g = PhaseGrid(prob)
    nm = nelder_mead(g, max_evaluations=max_evaluations)
    pl = plan_from_profile('nelder_mead', g, nm.profile, evaluations=nm.evaluations, wall_time=nm.wall_time)
    smp = pl.sample(1.0 / dt)
    met = pl.metrics()
    return dict(valve_kind=kind, direction=direction, engine_speed_rpm=float(rpm),
                **{k: smp[k] for k in ('time', 'theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage')},
                method='nelder_mead', topology=suite.drive.topology, params_digest=suite.digest(),
                ohmic_loss=met['ohmic_loss'], feasible=bool(nm.profile.feasible))


def presolved(grid, max_evaluations: int, *, name: str | None = None) -> Path:
    """:func:`planner_cache` (default 'budget<N>') holding ``grid``, both directions, solved
    through ctamd_planner's service with a Nelder–Mead budget of ``max_evaluations``."""
    from ctamd_planner.cache import PlanCache
    from ctamd_planner.service import PlannerService, ServiceConfig
    d = planner_cache(name or f'budget{max_evaluations}')
    svc = PlannerService(None, PlanCache(d), ServiceConfig(max_evaluations=max_evaluations))
    for job in svc.grid_jobs(grid):
        if svc.lookup(job) is None:
            svc.solve(job)
    return d


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix='.tmp')
    try:
        with os.fdopen(fd, 'wb') as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
