"""The one rule for an engine-speed command, used by the sim and the driver alike (no rclpy).

A command is a real number (not a bool), finite and in (0, max_rpm] rpm;
``max_rpm`` defaults to MAX_SPEED_RPM, the default of both nodes'
``max_speed_rpm`` parameter.
"""
from __future__ import annotations

import math

MAX_SPEED_RPM = 20000.0


def speed_command_error(rpm, max_rpm: float = MAX_SPEED_RPM) -> str:
    """'' for a valid engine-speed command, else why it is not."""
    if isinstance(rpm, bool) or not isinstance(rpm, (int, float)):
        return f'speed_rpm={rpm!r} is not a number'
    if not (math.isfinite(rpm) and 0 < rpm <= max_rpm):
        return f'speed_rpm={rpm!r} must be in (0, {max_rpm:g}] rpm'
    return ''
