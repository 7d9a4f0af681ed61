"""Crank model: a rate-limited engine-speed command, integrated to the crank angle."""
from __future__ import annotations

import math

from ctamd_model import ParameterError


class Crank:
    """speed → rate-limited towards the command; angle = ∫ 6·rpm dt (deg).

    The angle is kept unwrapped (``angle_total_deg``); ``angle_deg`` is it
    modulo 720 and ``cycle`` the completed four-stroke cycles.  Per step the
    speed moves by at most rate_limit·dt and the angle advances by the
    trapezoid of the (piecewise-linear) speed, which is exact for it.
    """

    def __init__(self, initial_speed_rpm: float, rate_limit: float, initial_angle_deg: float = 0.0):
        self.rate_limit = float(rate_limit)
        self._initial = (float(initial_speed_rpm), float(initial_angle_deg))
        self.reset()

    def reset(self):
        self.speed_rpm, self.angle_total_deg = self._initial
        self.speed_command_rpm = self.speed_rpm

    def set_speed_command(self, rpm: float):
        if isinstance(rpm, bool) or not isinstance(rpm, (int, float)) or not math.isfinite(rpm) or rpm <= 0:
            raise ParameterError(f'engine speed command must be a finite number > 0 rpm, got {rpm!r}')
        self.speed_command_rpm = float(rpm)

    def step(self, dt: float):
        s0 = self.speed_rpm
        dmax = self.rate_limit * dt
        s1 = s0 + min(max(self.speed_command_rpm - s0, -dmax), dmax)
        self.speed_rpm = s1
        self.angle_total_deg += 3.0 * (s0 + s1) * dt     # 6·rpm deg/s, trapezoid

    @property
    def angle_deg(self) -> float:
        return self.angle_total_deg % 720.0

    @property
    def cycle(self) -> int:
        return int(self.angle_total_deg // 720.0)
