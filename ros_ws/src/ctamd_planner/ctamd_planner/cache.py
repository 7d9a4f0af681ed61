"""Per-speed plan cache on disk (no rclpy).

What is stored
--------------
One entry per (problem, method, engine speed): the solution's current on the
problem's phase-plane grid (the plan is rebuilt from it by one evaluation, and
so re-verified), the Nelder–Mead parameters ``x`` (warm starts for the
neighbouring speeds), the outcome (``ok`` | ``infeasible`` | ``solver_failed``
with the binding limit and message), the evaluation count and budget.

Keys
----
Entries live in ``<dir>/<family>/<rpm>.npz``.  The *family* is a hash of the
planner version (a hash of the core sources that compute plans), the method and
``Problem.key()`` — which holds ``SuiteParams.digest()`` of the (overridden)
model, drive and limits, the direction, valve kind and planner settings.  So a
changed YAML, override or planner source never finds an old entry: it gets a
new family.  The speed is part of the file name (rounded to 1e-3 rpm); the
service re-verifies an entry against the requested speed before serving it.

Writes are atomic (a temporary file in the same folder, then ``os.replace``),
so a crash or two processes sharing a folder never leave a torn entry; an
unreadable entry is treated as missing.
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import os
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .phase_plane import Problem

SCHEMA = 1
_CORE_SOURCES = ('phase_plane.py', 'optimiser.py', 'reference.py', 'baseline.py', 'collocation.py')
_version = None


def planner_version() -> str:
    """Package version + a hash of the core sources (a solver change invalidates the cache)."""
    global _version
    if _version is None:
        h = hashlib.sha256(f'schema {SCHEMA}'.encode())
        here = Path(__file__).resolve().parent
        for name in _CORE_SOURCES:
            try:
                h.update(name.encode() + b'\0' + (here / name).read_bytes())
            except OSError:
                h.update(name.encode() + b'\0missing')
        _version = '0.1.0+' + h.hexdigest()[:12]
    return _version


def default_cache_dir() -> Path:
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return Path(base) / 'ctamd_planner'


def family_key(prob: Problem, method: str, version: str | None = None) -> str:
    blob = json.dumps({'schema': SCHEMA, 'version': version or planner_version(), 'method': method,
                       'digest': prob.suite.digest(), 'problem': prob.key()}, sort_keys=True, default=float)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def rpm_tag(rpm: float) -> str:
    return f'{float(rpm):.3f}'


@dataclass
class Entry:
    """One solved (or failed) speed of one problem family."""

    rpm: float
    method: str
    status: str                          # 'ok' | 'infeasible' | 'solver_failed'
    current: np.ndarray | None = None    # A, on the problem's PhaseGrid
    x: np.ndarray | None = None          # Nelder–Mead parameters (warm starts)
    loss: float = float('nan')           # J
    evaluations: int = 0
    wall_time: float = 0.0               # s
    budget: int = 0                      # max_evaluations the solve had (0: not an NM solve)
    limit: str = ''                      # binding limit (status infeasible)
    message: str = ''
    created: float = field(default_factory=time.time)

    STATUSES = ('ok', 'infeasible', 'solver_failed')

    @property
    def hit_budget(self) -> bool:
        """True if Nelder–Mead stopped on its evaluation budget rather than converging."""
        return self.budget > 0 and self.evaluations >= self.budget

    def meta(self) -> dict:
        d = asdict(self)
        d.pop('current')
        d.pop('x')
        return d

    def to_bytes(self) -> bytes:
        buf = io.BytesIO()
        empty = np.zeros(0)
        np.savez(buf, meta=np.array(json.dumps(self.meta(), default=float)),
                 current=empty if self.current is None else np.asarray(self.current, dtype=float),
                 x=empty if self.x is None else np.asarray(self.x, dtype=float))
        return buf.getvalue()

    @classmethod
    def from_file(cls, path: Path) -> 'Entry':
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z['meta']))
            cur, x = z['current'], z['x']
            meta['current'] = cur.copy() if cur.size else None
            meta['x'] = x.copy() if x.size else None
        e = cls(**meta)
        if e.status not in cls.STATUSES or not math.isfinite(e.rpm):
            raise ValueError(f'bad cache entry {path}')
        return e


class PlanCache:
    """Memory + disk (``directory`` None: memory only) store of :class:`Entry`."""

    def __init__(self, directory: str | os.PathLike | None = None, version: str | None = None):
        self.dir = Path(directory).expanduser() if directory else None
        self.version = version or planner_version()
        self._lock = threading.RLock()
        self._mem: dict[str, dict[str, Entry]] = {}     # family → rpm tag → entry
        self._scanned: set[str] = set()
        self.errors: list[str] = []                      # unreadable files seen (for logs)
        self._family_memo: dict[tuple, str] = {}          # (problem at a unit speed, method) → family
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)

    # -- keys -------------------------------------------------------------------
    FAMILY_MEMO = 1024

    def family(self, prob: Problem, method: str) -> str:
        # the key hashes the model's digest (a JSON dump, ~0.3 ms): remembered per problem, whatever
        # its speed (a served request needs the families of several speeds)
        k = (prob.replace(rpm=1.0), method)
        fam = self._family_memo.get(k)
        if fam is None:
            fam = family_key(prob, method, self.version)
            if len(self._family_memo) >= self.FAMILY_MEMO:
                self._family_memo.clear()
            self._family_memo[k] = fam
        return fam

    def key(self, prob: Problem, method: str) -> str:
        return f'{self.family(prob, method)}/{rpm_tag(prob.rpm)}'

    # -- access -------------------------------------------------------------------
    def _family_entries(self, fam: str) -> dict[str, Entry]:
        with self._lock:
            ents = self._mem.setdefault(fam, {})
            if fam not in self._scanned and self.dir is not None:
                self._scanned.add(fam)
                d = self.dir / fam
                if d.is_dir():
                    for p in sorted(d.glob('*.npz')):
                        tag = p.stem
                        if tag in ents:
                            continue
                        try:
                            ents[tag] = Entry.from_file(p)
                        except Exception as e:  # noqa: BLE001 - a torn/foreign file is just missing
                            self.errors.append(f'{p}: {e}')
            return ents

    def get(self, prob: Problem, method: str) -> Entry | None:
        fam = self.family(prob, method)
        tag = rpm_tag(prob.rpm)
        with self._lock:
            ents = self._family_entries(fam)
            e = ents.get(tag)
            if e is None and self.dir is not None:
                # another process may have written it since the scan
                p = self.dir / fam / f'{tag}.npz'
                if p.is_file():
                    try:
                        e = ents[tag] = Entry.from_file(p)
                    except Exception as err:  # noqa: BLE001
                        self.errors.append(f'{p}: {err}')
            return e

    def put(self, prob: Problem, method: str, entry: Entry, persist: bool = True) -> Entry:
        """Store an entry; ``persist=False`` keeps it in memory only (e.g. one loaded from a plan map)."""
        fam = self.family(prob, method)
        tag = rpm_tag(prob.rpm)
        with self._lock:
            self._family_entries(fam)[tag] = entry
        if self.dir is not None and persist:
            d = self.dir / fam
            d.mkdir(parents=True, exist_ok=True)
            info = d / 'family.json'
            if not info.exists():
                atomic_write(info, json.dumps({'version': self.version, 'method': method,
                                                     'problem': prob.key()}, indent=1,
                                                    default=float).encode())
            atomic_write(d / f'{tag}.npz', entry.to_bytes())
        return entry


    def entries(self, prob: Problem, method: str) -> list[Entry]:
        """Every entry of this problem's family (all speeds), sorted by speed."""
        with self._lock:
            return sorted(self._family_entries(self.family(prob, method)).values(), key=lambda e: e.rpm)

    def nearest(self, prob: Problem, method: str, usable=lambda e: True, same_speed: bool = False) -> Entry | None:
        """The entry at the speed nearest (in log speed) to prob.rpm; other than prob.rpm itself
        unless ``same_speed`` (a related problem's entry at this speed is the best start)."""
        tag = rpm_tag(prob.rpm)
        best, dist = None, math.inf
        for e in self.entries(prob, method):
            if (rpm_tag(e.rpm) == tag and not same_speed) or not usable(e):
                continue
            d = abs(math.log(e.rpm / prob.rpm))
            if d < dist:
                best, dist = e, d
        return best


_UMASK = os.umask(0o022)      # read the process umask (os.umask can only set it) and put it back
os.umask(_UMASK)


def atomic_write(path: Path, data: bytes, shared: bool = False):
    """Write ``data`` to ``path`` atomically (a temporary file in the same folder, then os.replace),
    so a crash or a second writer never leaves a torn file.  ``shared``: readable as the umask
    allows (mkstemp's 0600 would hide e.g. a plan map from other users)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix='.' + path.name + '.', suffix='.tmp')
    try:
        if shared:
            os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, 'wb') as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
