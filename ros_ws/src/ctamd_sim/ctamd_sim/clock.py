"""The decimated /clock: which control steps publish it (no rclpy).

The sim steps at the control rate (20 kHz), but nodes that follow /clock
through ``use_sim_time`` (planner, recorder, speed_profile, the driver's
diagnostics stamps) need no 50 µs resolution, and each /clock message wakes
every one of them.  So /clock is published every :func:`clock_every` steps,
``clock.rate_hz`` times per simulated second (1 kHz by default: a 1 ms grid).
The lock-step pair does not use /clock: the driver takes its time from the
step index and stamp of each ActuatorState.

Include :data:`SCHEMA` in a node's schema (the sim's, and a node stepping the
sim itself) and call :func:`clock_every` with its control step.
"""
from __future__ import annotations

from ctamd_runtime.schema import ConfigError, Param, Schema

DEFAULT_RATE_HZ = 1000.0


def clock_every(dt: float, rate_hz: float) -> int:
    """Control steps between two /clock messages: 1/(dt·rate_hz), a whole number.

    A rate at or above the control rate gives every step; otherwise the control
    rate must be a whole multiple of it (1 kHz at 20 kHz: every 20 steps), so
    /clock ticks on an exact grid of simulated time.  ConfigError otherwise.
    """
    if not dt > 0 or not rate_hz > 0:
        raise ConfigError(f'clock.rate_hz {rate_hz:g} Hz and the control step {dt:g} s must be > 0')
    ratio = 1.0 / (dt * rate_hz)
    if ratio <= 1.0 + 1e-9:
        return 1
    n = round(ratio)
    if abs(ratio - n) > 1e-9 * ratio:
        raise ConfigError(f'clock.rate_hz {rate_hz:g} Hz does not divide the control rate {1.0 / dt:g} Hz '
                          f'({ratio:.6g} steps per /clock); choose e.g. {1.0 / (dt * max(n, 1)):g} Hz')
    return n


def control_dt(cfg: dict) -> float:
    """The control step of a resolved config: ``control_dt`` if set, else 1/``control_rate_hz``."""
    return cfg.get('control_dt') or 1.0 / cfg['control_rate_hz']


def _check(cfg: dict):
    clock_every(control_dt(cfg), cfg['clock.rate_hz'])


SCHEMA = Schema('clock', (
    Param('clock.rate_hz', DEFAULT_RATE_HZ, '/clock messages per simulated second: every 1/(rate·dt) steps, a whole '
          'number (the control rate or more: every step); the lock-step pair works from step indices',
          unit='Hz', lo=1e-3, hi=1e9),
), check=_check)
