"""Ohmic loss and the energy drawn from the supply, per drive topology.

Voltages are in the coordinates of the current the stage carries, s = ±1
(DriveParams.current_sign; an H-bridge may carry either).  A two-level stage
switches between ``lo`` and ``hi`` (carried sense); an average voltage u is a
duty d = (u − lo)/(hi − lo):

- ``h_bridge``, ``asymmetric_half_bridge``: lo = −Vbus, hi = +Vbus; the bus
  gives V·I and takes back what the coil returns (regenerative);
- ``single_switch``: on → +Vbus, off → the turn-off clamp −Vclamp, so
  d = (s·V + Vclamp)/(Vbus + Vclamp); the bus gives d·Vbus·|I| and nothing
  comes back, the clamp burns (1 − d)·Vclamp·|I|.

Two sample conventions: *nodes* (a plan: V and I are values at the samples,
integrated by the trapezoid rule) and *held* (a control-rate trace: V[k] was
applied over (t[k−1], t[k]] while the current went from I[k−1] to I[k]).
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import trapezoid

from .jit import jitable
from .params import DriveParams


@jitable
def duty(u, lo, hi):
    """On-time fraction of a stage switching between lo and hi for the average u (clipped)."""
    return (np.minimum(np.maximum(u, lo), hi) - lo) / (hi - lo)


@jitable
def bus_coefficient(single, d, v, vbus, s):
    """Bus power per ampere of coil current (P_bus = c·I for a current of the carried sign s):
    d·Vbus in the carried sense for the single switch, the voltage itself otherwise."""
    if single:
        return d * (vbus * s)
    return v


@jitable
def clamp_coefficient(d, vclamp, s):
    """Single-switch clamp power per ampere of coil current: (1 − d)·Vclamp in the carried sense."""
    return (1.0 - d) * (vclamp * s)


def drive_levels(drive: DriveParams) -> tuple[float, float]:
    """(lo, hi): the voltages the stage switches between, in the carried sense."""
    lo = -drive.clamp_voltage if drive.topology == 'single_switch' else -drive.bus_voltage
    return lo, drive.bus_voltage


def single_switch_duty(drive: DriveParams, voltage):
    """d = (s·V + Vclamp)/(Vbus + Vclamp), clipped to [0, 1]: the one single-switch duty."""
    return duty(drive.current_sign * np.asarray(voltage, dtype=float), -drive.clamp_voltage,
                drive.bus_voltage)


def bus_power(drive: DriveParams, voltage, current):
    """Power drawn from the bus at coil voltage V and current I, W.

    For the single switch the current counts by its size: a measured current may dip below
    zero by noise, the stage carries one sign only."""
    if drive.topology == 'single_switch':
        s = drive.current_sign
        d = single_switch_duty(drive, voltage)
        return bus_coefficient(True, d, voltage, drive.bus_voltage, s) * (s * np.abs(current))
    return np.asarray(voltage) * np.asarray(current)


def supply_increment(drive: DriveParams, h, voltage, i0, i1):
    """Bus energy over one step of length h with ``voltage`` held while the current goes i0 → i1."""
    if drive.topology == 'single_switch':
        i0, i1 = np.abs(i0), np.abs(i1)
    return h * bus_power(drive, voltage, 0.5 * (i1 + i0))


@jitable
def ohmic_increment(R, h, i0, i1):
    """∫R·I² dt over one step of length h while the current goes i0 → i1 (trapezoid), J."""
    return R * 0.5 * (i0 * i0 + i1 * i1) * h


def ohmic_loss(p, t, current):
    """E = ∫R·I² dt over samples (time along axis 0; trapezoid), J."""
    return trapezoid(p.R * np.asarray(current, dtype=float) ** 2, np.asarray(t, dtype=float), axis=0)


def coil_energy(t, voltage, current):
    """∫V·I dt at the coil terminals over node samples, J (negative parts: energy returned)."""
    return trapezoid(np.asarray(voltage) * np.asarray(current), np.asarray(t, dtype=float), axis=0)


def supply_energy(drive: DriveParams, t, voltage, current, held: bool = False):
    """Energy drawn from the bus by the drive's topology over a sampled transition, J.

    held=False: node samples (trapezoid of the bus power); held=True: voltage[k] applied over
    the step ending at t[k] (a control-rate trace; the step into sample 0 is not counted)."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(voltage, dtype=float)
    i = np.asarray(current, dtype=float)
    if held:
        h = np.diff(t).reshape((-1,) + (1,) * (i.ndim - 1))
        return np.sum(supply_increment(drive, h, v[1:], i[:-1], i[1:]), axis=0)
    if drive.topology == 'single_switch':
        return trapezoid(bus_power(drive, v, i), t, axis=0)
    return coil_energy(t, v, i)
