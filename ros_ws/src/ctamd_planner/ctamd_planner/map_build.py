"""Building a plan map (no rclpy): chains of speeds, solved by continuation on any executor.

A *chain* is one (bus voltage, gas force, valve kind, direction) over all the
map's speeds, solved in ascending speed through a PlannerService of its own
(the node's validation, solvers, verification and cache rules): each speed's
Nelder–Mead run warm-starts from its solved neighbour's ``x`` (the Runs'
nearest-speed rule), and once a speed is confirmed infeasible every faster
one is at once (the limits only tighten with speed).  A chain is one task; the
chains run in parallel on a ``concurrent.futures``-style executor (a process
pool, or a Dask cluster's ``Client.get_executor()``).  A chain depends only on
its spec, so any executor gives the same map.

Without a gas force the valve kind does not enter the physics: the exhaust
chain is the intake chain, solved once and labelled twice.
"""
from __future__ import annotations

import dataclasses
import math
import time
import warnings
from concurrent.futures import as_completed
from dataclasses import dataclass

from ctamd_model import load_suite

from .cache import Entry, planner_version
from .errors import Infeasible, PlannerError
from .map_file import MapMeta, MapPoint, PlanMap
from .request import PlanRequest
from .service import PlannerService, ServiceConfig
from .solvers import SOLVERS
from .solvers.runs import CachedSolver

# The yardstick of the gaps: the collocation reference when registered, else the SLSQP reference.
YARDSTICK = 'collocation' if 'collocation' in SOLVERS else 'reference'
MAP_METHODS = tuple(n for n, cls in SOLVERS.items() if issubclass(cls, CachedSolver))   # those with Entries


@dataclass(frozen=True)
class ChainSpec:
    """One chain's task: everything its solves depend on (picklable, sent to a worker)."""

    model_file: str
    bus_voltage: float
    gas_force: float
    kind: str                  # canonical: 'intake' unless there is a gas force
    direction: str
    speeds: tuple              # rpm, ascending
    method: str
    yardstick: str             # '' = no reference solves
    max_evaluations: int
    hump_velocity: float
    time_margin: float
    reference_time_limit: float
    solve_time_limit: float

    def label(self) -> str:
        gas = f' {self.gas_force:g} N' if self.gas_force else ''
        return f'{self.kind}/{self.direction} {self.bus_voltage:g} V{gas}'


@dataclass
class ChainResult:
    spec: ChainSpec
    points: list               # MapPoint, one per speed
    entries: list              # Entry | None
    references: list           # Entry | None


def chain_service(spec: ChainSpec) -> PlannerService:
    suite = load_suite(spec.model_file, {'drive': {'bus_voltage': spec.bus_voltage}})
    cfg = ServiceConfig(method=spec.method, max_evaluations=spec.max_evaluations, hump_velocity=spec.hump_velocity,
                        time_margin=spec.time_margin,
                        min_speed_rpm=min(1.0, min(spec.speeds)), max_speed_rpm=max(1e5, max(spec.speeds)),
                        fallback_to_reference=False, reference_time_limit=spec.reference_time_limit,
                        solve_time_limit=spec.solve_time_limit,
                        yardstick=False)        # the chain asks for spec.yardstick itself, when wanted
    return PlannerService(suite, None, cfg)


def solve_chain(spec: ChainSpec, sink=None) -> ChainResult:
    """Solve one chain, speed after speed (the task an executor runs); ``sink(point_summary(...))``
    after each speed, if given (progress from inside the task; it does not touch the results)."""
    svc = chain_service(spec)
    res = ChainResult(spec, [], [], [])
    for rpm in spec.speeds:
        with warnings.catch_warnings():
            # a trial current that stalls the valve gives NaN times: the optimiser scores it, the
            # warning would only bury the progress lines
            warnings.filterwarnings('ignore', 'invalid value encountered', RuntimeWarning)
            p, e, r = _solve_point(svc, spec, rpm)
        res.points.append(p)
        res.entries.append(e)
        res.references.append(r)
        if sink is not None:
            sink(point_summary(spec, p))
    return res


def point_summary(spec: ChainSpec, p: MapPoint) -> dict:
    """What a progress line says about a finished point (plain values: it may cross processes)."""
    return {'chain': (spec.bus_voltage, spec.gas_force, spec.kind, spec.direction), 'label': spec.label(),
            'rpm': p.rpm, 'status': p.status, 'limit': p.limit, 'loss': p.loss}


def _solve(svc: PlannerService, req: PlanRequest):
    """(job, solved, error): the service's answer to a request, its typed error kept."""
    job = None
    try:
        job = svc.resolve(req)
        return job, svc.solve(job), None      # solve answers from the cache when it can
    except PlannerError as err:
        return job, None, err


def _solve_point(svc: PlannerService, spec: ChainSpec, rpm: float):
    req = PlanRequest(rpm, spec.kind, spec.direction, spec.method, gas_force_peak=spec.gas_force)
    t0 = time.perf_counter()
    job, solved, err = _solve(svc, req)
    wall = time.perf_counter() - t0
    entry = svc.cache.get(job.problem, spec.method) if job is not None else None
    if entry is None and isinstance(err, Infeasible):
        # known at once (e.g. a slower speed was infeasible): record the verdict the cache would give
        entry = Entry(rpm, spec.method, 'infeasible', limit=err.limit, message=str(err))
    kw = dict(rpm=rpm, bus_voltage=spec.bus_voltage, gas_force=spec.gas_force, kind=spec.kind,
              direction=spec.direction, method=spec.method, wall_time=wall, model_digest=svc.suite.digest(),
              family=svc.cache.family(job.problem, spec.method) if job is not None else '')
    if solved is not None:
        m = solved.plan.metrics()
        kw.update(status='ok', loss=m['ohmic_loss'], supply_energy=m['supply_energy'], t_5_95=m['t_5_95'],
                  landing_velocity=m['landing_velocity'], peak_voltage=m['peak_voltage'],
                  peak_current=m['peak_current'], evaluations=int(m['evaluations']))
    else:
        status = 'infeasible' if isinstance(err, Infeasible) else 'solver_failed'
        kw.update(status=status, limit=getattr(err, 'limit', '') or (entry.limit if entry else ''),
                  message=str(err), evaluations=entry.evaluations if entry else 0)
    ref = None
    if spec.yardstick and solved is not None:
        rjob, rsolved, rerr = _solve(svc, dataclasses.replace(req, method=spec.yardstick))
        ref = svc.cache.get(rjob.problem, spec.yardstick) if rjob is not None else None
        if rsolved is not None:
            kw['reference_loss'] = rl = rsolved.plan.metrics()['ohmic_loss']
            kw['gap'] = kw['loss'] / rl - 1.0 if rl > 0 else math.nan
        else:
            kw['message'] = f'{spec.yardstick}: {rerr}'
    elif spec.yardstick and job is not None:
        # no plan: keep what confirming the failure solved (a node then falls back to it at once)
        ref = svc.cache.get(job.problem, spec.yardstick)
        if ref is not None and ref.status == 'ok':
            kw['reference_loss'] = ref.loss
    return MapPoint(**kw), entry, ref


# -- the whole map -------------------------------------------------------------------
@dataclass(frozen=True)
class MapSpec:
    """The map asked for: its axes and solve settings."""

    speeds: tuple
    bus_voltages: tuple
    gas_forces: tuple
    kinds: tuple
    directions: tuple
    method: str = 'nelder_mead'
    reference: bool = False
    model_file: str = ''
    max_evaluations: int = ServiceConfig.max_evaluations
    hump_velocity: float = ServiceConfig.hump_velocity
    time_margin: float = ServiceConfig.time_margin
    reference_time_limit: float = ServiceConfig.reference_time_limit
    solve_time_limit: float = ServiceConfig.solve_time_limit

    def labelled(self) -> list:
        """(bus, gas, kind, direction) of every map series; a gas force only for exhaust opening."""
        return [(v, g, k, d) for v in self.bus_voltages for g in self.gas_forces for k in self.kinds
                for d in self.directions if g == 0 or (k, d) == ('exhaust', 'open')]

    def chains(self) -> list[ChainSpec]:
        """One ChainSpec per distinct problem (canonical kind), in the order of labelled()."""
        out = {}
        for v, g, k, d in self.labelled():
            key = (v, g, k if g > 0 else 'intake', d)
            if key not in out:
                out[key] = ChainSpec(self.model_file, v, g, key[2], d, tuple(sorted(self.speeds)), self.method,
                                     YARDSTICK if self.reference else '', self.max_evaluations,
                                     self.hump_velocity, self.time_margin, self.reference_time_limit,
                                     self.solve_time_limit)
        return list(out.values())

    def meta(self) -> MapMeta:
        return MapMeta(planner_version(), self.model_file, load_suite(self.model_file).digest(), self.method,
                       YARDSTICK if self.reference else '', tuple(sorted(self.speeds)), self.bus_voltages,
                       self.gas_forces, self.kinds, self.directions, self.max_evaluations, self.hump_velocity,
                       self.time_margin, created=time.time())


def build_map(spec: MapSpec, executor, progress=lambda done, total, result, elapsed: None, sink=None) -> PlanMap:
    """Solve every chain on ``executor`` (``submit`` → futures); ``progress`` after each finished chain,
    ``sink`` (picklable) in the task after each point."""
    meta = spec.meta()
    chains = spec.chains()
    t0 = time.monotonic()
    futures = {executor.submit(solve_chain, c, sink): i for i, c in enumerate(chains)}
    results = [None] * len(chains)
    for n, fut in enumerate(as_completed(futures), 1):
        r = fut.result()
        results[futures[fut]] = r
        progress(n, len(chains), r, time.monotonic() - t0)
    by_key = {(r.spec.bus_voltage, r.spec.gas_force, r.spec.kind, r.spec.direction): r for r in results}
    pm = PlanMap(meta)
    for v, g, k, d in spec.labelled():
        r = by_key[(v, g, k if g > 0 else 'intake', d)]
        for p, e, ref in zip(r.points, r.entries, r.references):
            pm.points.append(dataclasses.replace(p, kind=k))
            pm.entries.append(e)
            pm.references.append(ref)
    return pm
