"""Normalised torque shapes as functions of the electrical angle.

A shape f(θe) is dimensionless; the torque is a constant times it:
cogging T_c = Kc·f_c(θe), electrical T_e = Kt·I·f_e(θe).  The same f_e is the
back-EMF shape, so the motor model stays energy-consistent.

Two kinds, chosen in YAML:
- ``sinusoidal`` with a harmonic ``order`` and ``sign`` (cogging: order 2,
  sign −1 → −sin 2θe; electrical: order 1, sign +1 → sin θe);
- ``table``: measured samples (θe in degrees, value), periodic over 360° el and
  interpolated by a periodic cubic spline, so a bench measurement drops in.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline


class ParameterError(ValueError):
    """A parameter is missing, of the wrong kind, or non-physical."""


@dataclass(frozen=True)
class TorqueShape:
    kind: str = 'sinusoidal'
    order: int = 1
    sign: float = 1.0
    angle_e_deg: tuple = ()
    value: tuple = ()
    _spline: object = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.kind == 'sinusoidal':
            if int(self.order) != self.order or self.order < 1:
                raise ParameterError(f'sinusoidal shape order must be a positive integer, got {self.order}')
            if self.sign not in (1, -1, 1.0, -1.0):
                raise ParameterError(f'sinusoidal shape sign must be +1 or -1, got {self.sign}')
        elif self.kind == 'table':
            ang = np.asarray(self.angle_e_deg, dtype=float)
            val = np.asarray(self.value, dtype=float)
            if ang.ndim != 1 or ang.size < 4 or ang.shape != val.shape:
                raise ParameterError('table shape needs angle_e_deg and value of equal length >= 4')
            if not (np.all(np.isfinite(ang)) and np.all(np.isfinite(val))):
                raise ParameterError('table shape contains NaN or inf')
            if np.any(np.diff(ang) <= 0):
                raise ParameterError('table shape angle_e_deg must be strictly increasing')
            if ang[-1] - ang[0] >= 360.0:
                raise ParameterError('table shape must span less than one 360° el period (it is made periodic)')
            # Close the period so the spline is periodic and smooth across ±180°.
            a = np.deg2rad(np.append(ang, ang[0] + 360.0))
            v = np.append(val, val[0])
            object.__setattr__(self, '_spline', CubicSpline(a, v, bc_type='periodic'))
            object.__setattr__(self, 'angle_e_deg', tuple(ang.tolist()))
            object.__setattr__(self, 'value', tuple(val.tolist()))
        else:
            raise ParameterError(f"torque shape kind must be 'sinusoidal' or 'table', got {self.kind!r}")

    @classmethod
    def from_dict(cls, d: dict | None, default: 'TorqueShape') -> 'TorqueShape':
        if d is None:
            return default
        if not isinstance(d, dict):
            raise ParameterError(f'torque shape must be a mapping, got {d!r}')
        unknown = set(d) - {'kind', 'order', 'sign', 'angle_e_deg', 'value'}
        if unknown:
            raise ParameterError(f'unknown torque shape keys: {sorted(unknown)}')
        kw = dict(d)
        if 'angle_e_deg' in kw:
            kw['angle_e_deg'] = tuple(kw['angle_e_deg'])
        if 'value' in kw:
            kw['value'] = tuple(kw['value'])
        kind = kw.get('kind', default.kind)
        if kind == 'sinusoidal':
            kw.setdefault('order', default.order if default.kind == 'sinusoidal' else 1)
            kw.setdefault('sign', default.sign if default.kind == 'sinusoidal' else 1.0)
        return cls(**kw)

    def to_dict(self) -> dict:
        if self.kind == 'sinusoidal':
            return {'kind': 'sinusoidal', 'order': int(self.order), 'sign': float(self.sign)}
        return {'kind': 'table', 'angle_e_deg': list(self.angle_e_deg), 'value': list(self.value)}

    def _wrapped(self, theta_e):
        return np.mod(theta_e - np.deg2rad(self.angle_e_deg[0]), 2 * np.pi) + np.deg2rad(self.angle_e_deg[0])

    def __call__(self, theta_e):
        """f(θe), θe in radians (any shape of array)."""
        theta_e = np.asarray(theta_e, dtype=float)
        if self.kind == 'sinusoidal':
            return self.sign * np.sin(self.order * theta_e)
        return self._spline(self._wrapped(theta_e))

    def derivative(self, theta_e):
        """df/dθe (per electrical radian)."""
        theta_e = np.asarray(theta_e, dtype=float)
        if self.kind == 'sinusoidal':
            return self.sign * self.order * np.cos(self.order * theta_e)
        return self._spline(self._wrapped(theta_e), 1)

    def antiderivative(self, theta_e):
        """F(θe) with dF/dθe = f, F defined up to a constant (consistent per shape).

        For tables it is evaluated on the unwrapped angle, so it is only valid
        inside the table's span (ActuatorParams checks the stroke lies there).
        """
        theta_e = np.asarray(theta_e, dtype=float)
        if self.kind == 'sinusoidal':
            return -self.sign * np.cos(self.order * theta_e) / self.order
        # Integrate the spline from the table's first angle; the table must
        # cover the stroke (checked by ActuatorParams).
        return self._spline.antiderivative()(theta_e)


COGGING_DEFAULT = TorqueShape('sinusoidal', order=2, sign=-1.0)
ELECTRICAL_DEFAULT = TorqueShape('sinusoidal', order=1, sign=1.0)
