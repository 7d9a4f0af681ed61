"""Valve layout: names, kinds, cylinders and each cylinder's firing phase.

Default: 4 cylinders × (intake a, intake b, exhaust a, exhaust b) = 16 valves
named ``cyl{n}_{intake|exhaust}_{x}``, firing order 1-3-4-2: the i-th cylinder
of the firing order has its firing TDC at i·720/cylinders crank degrees
(cylinder 1 at 0°).  Valve timing belongs to the driver; the sim only needs
the names, the kinds (for the exhaust gas force) and the phases.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ctamd_model import ParameterError

NAME_RE = re.compile(r'^cyl(\d+)_(intake|exhaust)_(\w+)$')


@dataclass(frozen=True)
class ValveLayout:
    names: tuple
    kinds: tuple            # 'intake' | 'exhaust'
    cylinders: tuple        # 1-based cylinder numbers
    firing_tdc_deg: tuple   # per valve: its cylinder's firing TDC, crank deg in [0, 720)

    @property
    def n(self) -> int:
        return len(self.names)

    @property
    def is_exhaust(self) -> np.ndarray:
        return np.array([k == 'exhaust' for k in self.kinds], dtype=bool)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f'unknown valve {name!r}; valves: {list(self.names)}') from None

    @classmethod
    def from_config(cls, cfg: dict) -> 'ValveLayout':
        ncyl = cfg['valves.cylinders']
        order = list(cfg['valves.firing_order'])
        if sorted(order) != list(range(1, ncyl + 1)):
            raise ParameterError(f'valves.firing_order {order} must be a permutation of 1..{ncyl}')
        phase = {c: i * 720.0 / ncyl for i, c in enumerate(order)}
        intake, exhaust = list(cfg['valves.intake']), list(cfg['valves.exhaust'])
        all_names = [f'cyl{c}_{kind}_{x}' for c in range(1, ncyl + 1)
                     for kind, xs in (('intake', intake), ('exhaust', exhaust)) for x in xs]
        names = list(cfg['valves.names']) or all_names
        if not names:
            raise ParameterError('sim config: the valve layout has no valves')
        if len(set(names)) != len(names):
            raise ParameterError(f'valves.names has duplicates: {names}')
        kinds, cyls = [], []
        for nm in names:
            m = NAME_RE.match(nm)
            if not m or not 1 <= int(m.group(1)) <= ncyl:
                raise ParameterError(f'valve name {nm!r} must be cyl<1..{ncyl}>_<intake|exhaust>_<suffix>')
            cyls.append(int(m.group(1)))
            kinds.append(m.group(2))
        return cls(tuple(names), tuple(kinds), tuple(cyls), tuple(phase[c] for c in cyls))
