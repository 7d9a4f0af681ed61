"""Power-stage models: what coil voltage the drive can apply, and at what supply cost.

All topologies are written in the coordinates of the current direction they
carry, ``s`` (±1): i = s·I ≥ 0, u = s·V.

- ``h_bridge`` (4 switches): any V in [−Vbus, +Vbus], either current sign.
  Bus power V·I (negative = regenerated into the bus).
- ``asymmetric_half_bridge`` (2 switches): u in [−Vbus, +Vbus] while current
  flows; with both switches off the diodes demagnetise the coil at −Vbus
  (regenerative); the current cannot cross zero.  Bus power u·i.
- ``single_switch`` (1 low-side switch + clamp): switch on → u = +Vbus, off →
  the current freewheels through the turn-off clamp at u = −Vclamp.  The
  averaged voltage u = d·Vbus − (1−d)·Vclamp with duty d ∈ [0, 1].  The bus
  delivers d·Vbus·i; the clamp burns (1−d)·Vclamp·i.  Never the wrong sign.

A one-sign drive cannot push current through zero: when i = 0 and u is below
the coil's back-EMF the coil floats (the plant blocks dI/dt, see plant.py).

An over-current trip de-energises the valve's drive: every switch off, so the
current decays through the diodes / clamp at the off-voltage and then stays
at zero (for an H-bridge the direction is the current's at the trip).

``s`` is DriveParams.current_sign (default −1), so "+Vbus" means driving
current in the allowed direction.  The duty and the power per ampere are
ctamd_model's (ctamd_model.energy: the one duty formula).  The drive is the averaged model; with
``pwm`` the plant gets, per sub-step, the exact average of a centre-aligned
PWM waveform over that sub-step (the ripple resolved at sub-step level).
"""
from __future__ import annotations

import numpy as np

from ctamd_model import DriveParams, drive_levels
from ctamd_model.energy import bus_coefficient, clamp_coefficient, duty

#: relative tolerance before a command counts as over-range
OVER_RANGE_TOL = 1e-9


class Drive:
    OVER_RANGE_TOL = OVER_RANGE_TOL

    def __init__(self, dp: DriveParams, n: int, pwm: bool = False, pwm_frequency: float = 20e3):
        self.n = n
        self.single = dp.topology == 'single_switch'
        self.unipolar = dp.topology != 'h_bridge'
        self.vbus = dp.bus_voltage
        self.vclamp = dp.clamp_voltage
        self.current_limit = dp.current_limit
        self.sign = float(dp.current_sign) if self.unipolar else 1.0
        self.lo, self.hi = drive_levels(dp)
        self.pwm = bool(pwm)
        self.pwm_period = 1.0 / pwm_frequency
        # per-valve current direction (changes for a tripped H-bridge valve)
        self.s = np.full(n, self.sign)
        self.reset()

    def reset(self):
        self.s[:] = self.sign

    def sanitize(self, voltage):
        """NaN → 0, ±inf and over-range → clipped to what the drive can apply.

        Returns (clean float64 array, number of entries that were changed).
        """
        v = np.asarray(voltage, dtype=float)
        if v.shape != (self.n,):
            raise ValueError(f'voltage must have shape ({self.n},), got {v.shape}')
        s = self.sign
        u = s * v
        bad = ~np.isfinite(u)
        lim = OVER_RANGE_TOL * self.vbus
        over = (u > self.hi + lim) | (u < self.lo - lim)
        count = int(np.count_nonzero(bad | over))
        if count:
            u = np.where(np.isnan(u), 0.0, u)
            u = np.clip(u, self.lo, self.hi)
            v = s * u
        return v, count

    def trip(self, mask, current):
        """Record the current direction of newly tripped valves (H-bridge)."""
        if not self.unipolar:
            self.s[mask] = np.where(current[mask] < 0, -1.0, 1.0)

    def outputs(self, v_cmd, tripped, open_circuit, t0, dt, nsub):
        """Per control step: (V, cbus, cclamp, sig) for the plant.

        V: applied (averaged) voltage, shape (n,) — or (nsub, n) with PWM.
        cbus, cclamp: bus and clamp power per ampere of coil current (same
        shape as V): P_bus = cbus·I, P_clamp = cclamp·I.
        sig: per-valve one-sign constraint (0 = bipolar, ±1 = s·I ≥ 0).
        """
        s = self.s
        u = np.clip(self.sign * v_cmd, self.lo, self.hi) if self.unipolar else np.clip(v_cmd, self.lo, self.hi)
        # u: the command in the carried direction's coordinates (for an H-bridge s = +1 unless tripped)
        span = self.hi - self.lo
        d = duty(u, self.lo, self.hi)
        any_trip = tripped.any()
        if any_trip:
            d = np.where(tripped, 0.0, d)
        if self.pwm:
            d = self._pwm_fractions(d, t0, dt, nsub)        # (nsub, n)
            V = s * (self.lo + d * span)
        else:   # the clipped command itself (exact), or the off-voltage of a tripped valve
            V = s * np.where(tripped, self.lo, u) if any_trip else s * u
        cbus = bus_coefficient(self.single, d, V, self.vbus, s)
        cclamp = clamp_coefficient(d, self.vclamp, s) if self.single else None
        if open_circuit.any():
            V = np.where(open_circuit, 0.0, V)
        if self.unipolar:
            sig = s
        elif any_trip:
            sig = np.where(tripped, s, 0.0)
        else:
            sig = None
        return V, cbus, cclamp, sig

    def _pwm_fractions(self, d, t0, dt, nsub):
        """On-time fraction of each sub-step for a centre-aligned PWM of duty d."""
        T = self.pwm_period
        edges = t0 + dt * np.arange(nsub + 1) / nsub          # (nsub+1,)
        x = edges[:, None] / T
        off = 0.5 * (1.0 - d)[None, :]                         # on-window [off, off+d] in each period

        def cum(x):
            f = np.floor(x)
            return f * d + np.clip(x - f - off, 0.0, d)

        c = cum(x)
        return (c[1:] - c[:-1]) * (T * nsub / dt)
