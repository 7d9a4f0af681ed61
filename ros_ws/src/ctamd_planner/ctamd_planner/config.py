"""The planner service's settings (validated; the node fills them from its parameters)."""
from __future__ import annotations

import math
from dataclasses import dataclass

from .solvers import SOLVERS

SAMPLE_RATE_RANGE = (1.0e3, 1.0e6)   # Hz, of a request and of the default


@dataclass
class ServiceConfig:
    method: str = 'nelder_mead'          # default method
    sample_rate_hz: float = 20000.0      # default sample rate (the driver's control rate)
    hump_velocity: float = 0.12          # m/s over the far hump (at least)
    time_margin: float = 0.005           # plan to (1 − margin)·time limits (the closed loop's timing error)
    max_evaluations: int = 15000         # Nelder–Mead budget
    min_speed_rpm: float = 100.0
    max_speed_rpm: float = 20000.0
    confirm_with_reference: bool = True  # confirm a Nelder–Mead failure with the reference before INFEASIBLE
    fallback_to_reference: bool = True   # serve the reference plan when Nelder–Mead fails but it succeeds
    reference_time_limit: float = 60.0   # s, per reference solve
    yardstick: bool = True               # solve the collocation reference after each new plan: plans carry their gap
    solve_time_limit: float = 600.0      # s, per Nelder–Mead solve

    def __post_init__(self):
        if self.method not in SOLVERS:
            raise ValueError(f'method must be one of {tuple(SOLVERS)}, got {self.method!r}')
        lo, hi = SAMPLE_RATE_RANGE
        if not (math.isfinite(self.sample_rate_hz) and lo <= self.sample_rate_hz <= hi):
            raise ValueError(f'sample_rate_hz must be in [{lo:g}, {hi:g}] Hz, got {self.sample_rate_hz!r}')
        if not (math.isfinite(self.hump_velocity) and self.hump_velocity > 0):
            raise ValueError(f'hump_velocity must be > 0, got {self.hump_velocity!r}')
        if not (math.isfinite(self.time_margin) and 0 <= self.time_margin < 0.2):
            raise ValueError(f'time_margin must be in [0, 0.2), got {self.time_margin!r}')
        if int(self.max_evaluations) < 10:
            raise ValueError(f'max_evaluations must be >= 10, got {self.max_evaluations!r}')
        if not (0 < self.min_speed_rpm < self.max_speed_rpm and math.isfinite(self.max_speed_rpm)):
            raise ValueError('need 0 < min_speed_rpm < max_speed_rpm')
        for n in ('reference_time_limit', 'solve_time_limit'):
            if not getattr(self, n) > 0:
                raise ValueError(f'{n} must be > 0')
