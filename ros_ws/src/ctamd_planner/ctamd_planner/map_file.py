"""A plan map on disk (no rclpy): its metadata, its points, and installing it into a planner's cache.

A map is a folder:

* ``map.npz``: the plan data of every point, the cache Entry arrays
  (``current_<i>`` on the problem's phase-plane grid, ``x_<i>`` the
  Nelder–Mead parameters, ``ref_current_<i>`` the yardstick's current);
* ``map.json``: the metadata (:class:`MapMeta`, with its digest), one row per
  point (:class:`MapPoint`: metrics, status, gap, model digest, cache family)
  with the Entry fields beside it, and the sha256 of ``map.npz``.

Both are written atomically, ``map.npz`` first: ``map.json`` names the arrays
it belongs to, so a crash between the two (or a copied pair from two runs) is
detected on load, never served.

:func:`install` puts the points that belong to a planner's model into its plan
cache, under the family key the planner computes itself for that request: a
point whose key differs (another model, planner version or problem setting)
cannot be served by mistake, it is skipped with the reason.
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cache import Entry, atomic_write
from .errors import PlannerError
from .phase_plane import DIRECTIONS, VALVE_KINDS
from .request import PlanRequest

SCHEMA = 1
META_FILE = 'map.json'
ARRAYS_FILE = 'map.npz'
STATUSES = Entry.STATUSES


class MapFileError(ValueError):
    """A map folder that is missing, torn, of another schema or inconsistent."""


def _floats(name, values, positive=True) -> tuple:
    out = tuple(float(v) for v in values)
    if not out or any(not math.isfinite(v) or (v <= 0 if positive else v < 0) for v in out):
        raise MapFileError(f'{name} must be a non-empty list of finite numbers {"> 0" if positive else ">= 0"}, '
                           f'got {values!r}')
    return out


def _names(name, values, allowed) -> tuple:
    out = tuple(str(v) for v in values)
    if not out or any(v not in allowed for v in out):
        raise MapFileError(f'{name} must be a non-empty list of {allowed}, got {values!r}')
    return out


@dataclass(frozen=True)
class MapMeta:
    """What a map covers and what it was made with; ``digest()`` keys it (``created`` aside)."""

    planner_version: str
    model_file: str            # as given ('' = the shipped defaults)
    model_digest: str          # SuiteParams.digest() of the model WITHOUT the bus-voltage axis
    method: str                # the method every point was solved with
    yardstick: str             # the reference method of the gaps ('' = none)
    speeds: tuple              # rpm
    bus_voltages: tuple        # V
    gas_forces: tuple          # N (exhaust opening only)
    kinds: tuple
    directions: tuple
    max_evaluations: int       # Nelder–Mead budget per solve
    hump_velocity: float       # m/s
    time_margin: float         # plans meet (1 − margin)·the time limits
    created: float = 0.0       # s since the epoch (not part of the digest)
    schema: int = SCHEMA

    def __post_init__(self):
        put = lambda k, v: object.__setattr__(self, k, v)   # noqa: E731 - frozen: normalise in place
        if self.schema != SCHEMA:
            raise MapFileError(f'map schema {self.schema!r}, this planner reads schema {SCHEMA}')
        for k in ('planner_version', 'model_digest', 'method'):
            if not isinstance(getattr(self, k), str) or not getattr(self, k):
                raise MapFileError(f'{k} must be a non-empty string, got {getattr(self, k)!r}')
        put('speeds', _floats('speeds', self.speeds))
        put('bus_voltages', _floats('bus_voltages', self.bus_voltages))
        put('gas_forces', _floats('gas_forces', self.gas_forces, positive=False))
        put('kinds', _names('kinds', self.kinds, VALVE_KINDS))
        put('directions', _names('directions', self.directions, DIRECTIONS))
        if isinstance(self.max_evaluations, bool) or int(self.max_evaluations) < 1:
            raise MapFileError(f'max_evaluations must be >= 1, got {self.max_evaluations!r}')
        put('max_evaluations', int(self.max_evaluations))
        put('hump_velocity', _floats('hump_velocity', [self.hump_velocity])[0])
        if not (isinstance(self.time_margin, (int, float)) and 0 <= self.time_margin < 0.2):
            raise MapFileError(f'time_margin must be in [0, 0.2), got {self.time_margin!r}')
        put('time_margin', float(self.time_margin))
        put('created', float(self.created))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        d = self.to_dict()
        d.pop('created')
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=float).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class MapPoint:
    """One solved (or failed) point of a map: what it is, how it went, its metrics (SI units)."""

    rpm: float
    bus_voltage: float         # V
    gas_force: float           # N
    kind: str
    direction: str
    method: str                # the map's method
    status: str                # 'ok' | 'infeasible' | 'solver_failed'
    limit: str = ''            # the binding limit (infeasible) or what failed
    message: str = ''
    loss: float = math.nan     # J, ohmic
    supply_energy: float = math.nan   # J
    t_5_95: float = math.nan   # s
    landing_velocity: float = math.nan   # m/s
    peak_voltage: float = math.nan       # V
    peak_current: float = math.nan       # A
    evaluations: int = 0
    wall_time: float = 0.0     # s of the method's solve
    reference_loss: float = math.nan     # J, the yardstick's
    gap: float = math.nan      # loss / reference_loss − 1
    model_digest: str = ''     # SuiteParams.digest() of this point's model (bus voltage applied)
    family: str = ''           # the plan cache family key of (problem, method)

    def __post_init__(self):
        if self.status not in STATUSES:
            raise MapFileError(f'point status must be one of {STATUSES}, got {self.status!r}')
        if self.kind not in VALVE_KINDS or self.direction not in DIRECTIONS:
            raise MapFileError(f'bad point kind/direction {self.kind!r}/{self.direction!r}')
        for k in ('rpm', 'bus_voltage'):
            if not (math.isfinite(getattr(self, k)) and getattr(self, k) > 0):
                raise MapFileError(f'point {k} must be finite and > 0, got {getattr(self, k)!r}')

    @property
    def axes(self) -> tuple:
        return (self.bus_voltage, self.gas_force, self.kind, self.direction, self.rpm)

    def row(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_row(cls, row: dict) -> 'MapPoint':
        kw = {}
        for f in dataclasses.fields(cls):
            if f.name not in row:
                continue
            v = row[f.name]
            kw[f.name] = math.nan if v is None and f.type == 'float' else v
        return cls(**kw)


@dataclass
class PlanMap:
    """A map in memory: metadata, points, and per point the method's Entry and the yardstick's (or None)."""

    meta: MapMeta
    points: list = field(default_factory=list)         # MapPoint
    entries: list = field(default_factory=list)        # Entry | None, the method's
    references: list = field(default_factory=list)     # Entry | None, the yardstick's

    def __post_init__(self):
        n = len(self.points)
        if len(self.entries) != n or len(self.references) != n:
            raise MapFileError(f'{n} points but {len(self.entries)} entries and {len(self.references)} references')

    # -- writing ------------------------------------------------------------------
    def save(self, folder: str | os.PathLike) -> Path:
        d = Path(folder).expanduser()
        d.mkdir(parents=True, exist_ok=True)
        arrays = {}
        rows = []
        for i, (p, e, r) in enumerate(zip(self.points, self.entries, self.references)):
            rows.append({'point': p.row(), 'entry': _entry_meta(e, arrays, f'current_{i}', f'x_{i}'),
                         'reference': _entry_meta(r, arrays, f'ref_current_{i}', None)})
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        blob = buf.getvalue()
        atomic_write(d / ARRAYS_FILE, blob, shared=True)
        doc = {'meta': self.meta.to_dict(), 'meta_digest': self.meta.digest(),
               'arrays_sha256': hashlib.sha256(blob).hexdigest(), 'points': rows}
        atomic_write(d / META_FILE, json.dumps(doc, indent=1, allow_nan=False).encode(), shared=True)
        return d

    # -- reading ------------------------------------------------------------------
    @classmethod
    def load(cls, folder: str | os.PathLike) -> 'PlanMap':
        d = Path(folder).expanduser()
        try:
            doc = json.loads((d / META_FILE).read_text())
            blob = (d / ARRAYS_FILE).read_bytes()
        except (OSError, ValueError) as e:
            raise MapFileError(f'cannot read the plan map {d}: {e}') from None
        try:
            meta = MapMeta(**doc['meta'])
            if doc.get('meta_digest') != meta.digest():
                raise MapFileError(f'{d / META_FILE}: the metadata does not match its digest')
            if doc.get('arrays_sha256') != hashlib.sha256(blob).hexdigest():
                raise MapFileError(f'{d / ARRAYS_FILE} is not the one {META_FILE} was written with '
                                   '(torn or mixed copy)')
            with np.load(io.BytesIO(blob), allow_pickle=False) as z:
                arrays = {k: z[k].copy() for k in z.files}
            points, entries, refs = [], [], []
            for row in doc['points']:
                points.append(MapPoint.from_row(row['point']))
                entries.append(_entry_from(row['entry'], arrays))
                refs.append(_entry_from(row['reference'], arrays))
        except MapFileError:
            raise
        except (KeyError, TypeError, ValueError) as e:
            raise MapFileError(f'{d}: malformed plan map: {type(e).__name__}: {e}') from None
        return cls(meta, points, entries, refs)


def _entry_meta(e: Entry | None, arrays: dict, cur_key: str, x_key: str | None) -> dict | None:
    if e is None:
        return None
    m = e.meta()
    for k, v in m.items():
        if isinstance(v, float) and not math.isfinite(v):
            m[k] = None
    m['arrays'] = {}
    if e.current is not None:
        arrays[cur_key] = np.asarray(e.current, dtype=float)
        m['arrays']['current'] = cur_key
    if x_key is not None and e.x is not None:
        arrays[x_key] = np.asarray(e.x, dtype=float)
        m['arrays']['x'] = x_key
    return m


def _entry_from(m: dict | None, arrays: dict) -> Entry | None:
    if m is None:
        return None
    m = dict(m)
    names = m.pop('arrays')
    for k in ('loss', 'wall_time', 'rpm', 'created'):
        if m.get(k) is None:
            m[k] = math.nan
    e = Entry(**m, **{k: arrays[v] for k, v in names.items()})
    if e.status not in STATUSES:
        raise MapFileError(f'entry status {e.status!r}')
    return e


# -- serving from a map ----------------------------------------------------------------
@dataclass
class InstallReport:
    installed: int = 0
    references: int = 0
    skipped: Counter = field(default_factory=Counter)      # reason → count

    def summary(self, where: str = '') -> str:
        sk = sum(self.skipped.values())
        why = '; '.join(f'{n} {reason}' for reason, n in self.skipped.most_common())
        return (f'plan map {where}: {self.installed} plans installed in the cache (+{self.references} '
                f'reference entries), {sk} skipped' + (f' ({why})' if why else ''))


def install(pm: PlanMap, svc) -> InstallReport:
    """Put the map's entries that fit the planner service ``svc`` (PlannerService) into its cache.

    A point is installed under the family key the service itself gives the
    matching request, and only if that is the key the map recorded: another
    model, planner version or problem setting never matches.  Entries the cache
    already holds as final stay (a node's own full-budget solve wins).
    """
    rep = InstallReport()
    node_digest = svc.suite.digest()
    if pm.meta.model_digest != node_digest:
        rep.skipped[f'model digest mismatch (map {pm.meta.model_digest}, node {node_digest})'] += len(pm.points)
        return rep
    seen = set()
    for p, e, ref in zip(pm.points, pm.entries, pm.references):
        if e is None:
            rep.skipped['without plan data (the solve stopped early)'] += 1
            continue
        bus = p.bus_voltage if p.bus_voltage != svc.suite.drive.bus_voltage else 0.0
        try:
            job = svc.resolve(PlanRequest(p.rpm, p.kind, p.direction, p.method, bus_voltage=bus,
                                          gas_force_peak=p.gas_force))
        except PlannerError as err:
            rep.skipped[f'not a request this node accepts ({type(err).__name__})'] += 1
            continue
        fam = svc.cache.family(job.problem, p.method)
        if fam != p.family:
            reason = ('planner version differs' if pm.meta.planner_version != svc.cache.version
                      else 'problem settings differ (e.g. hump_velocity, time_margin)')
            rep.skipped[reason] += 1
            continue
        if job.key in seen:
            rep.skipped['the same problem as another point (without a gas force exhaust is intake)'] += 1
            continue
        seen.add(job.key)
        if svc.runs.final(svc.cache.get(job.problem, p.method)) is not None:
            rep.skipped['already in the cache'] += 1
            continue
        svc.cache.put(job.problem, p.method, e, persist=False)     # the map stays the source: no copies on disk
        rep.installed += 1
        if ref is not None and pm.meta.yardstick and svc.cache.get(job.problem, pm.meta.yardstick) is None:
            svc.cache.put(job.problem, pm.meta.yardstick, ref, persist=False)
            rep.references += 1
    return rep


def install_file(path: str | os.PathLike, svc) -> InstallReport:
    """Load the map folder ``path`` and install it (MapFileError if it cannot be read)."""
    return install(PlanMap.load(path), svc)
