"""Safety supervisor: faults, their safe actions and the bounds on both (no rclpy).

Faults are bits per valve (``faults`` array); stale actuator state is global.
The *safe action* of every fault is the same: the valve is **de-energised**
(0 V demanded from the command that answers the state in which the fault was
detected) and **no opening starts** on it until the faults are reset.  A
faulted valve that is latched open is then **closed once** with its closing
plan ("safe close"), unless the fault says the drive, the coil or the sensor
cannot be trusted (over-current, sensor, plant fault, stale state), after which
it stays de-energised latched closed.  A CTAMD valve de-energised mid-stroke
comes to rest wherever the cogging and the stops take it (the free valve's
stable point is the mid-stroke detent!), so a valve found latched closed, latched
open (then safe-closed) or stranded in between is reported (``position``).

Detection bounds (dt = control step, all measured from the first sample that
shows the condition):

==================  ======================================================  ============================
fault               condition                                               action within
==================  ======================================================  ============================
OVERCURRENT         |I measured| > overcurrent_a                            0 steps (same answer)
TRACKING            |lift ref − lift est| > tracking_tol_m for
                    tracking_debounce_steps consecutive steps in transit     debounce − 1 steps
HARD_LANDING        impact velocity > hard_landing_velocity                  0 steps (the impact's step)
MISSED_LANDING      not latched at the target contact by plan end +
                    landing_timeout_s                                       0 steps after that deadline
SENSOR              NaN/inf angle or current for sensor_nan_steps steps      sensor_nan_steps − 1 steps
PLANT               the plant flags a fault (stuck, open circuit, dropout,
                    drive trip) on the valve                                0 steps
STALE_STATE         no actuator state for stale_timeout_s (wall clock)       stale_timeout_s + the
                                                                            caller's check period
==================  ======================================================  ============================

Recovery: every fault but STALE_STATE stays until ``reset()`` (the reset_faults
service): they say something is wrong with a valve, its drive or its sensor.
STALE_STATE says only that the states stopped (the driver or the sim stalled);
it clears by itself (``check_recovery``, per answered state) once the states
are back and every valve has been latched at a contact, with finite sensors
and no plant fault, for ``stale_recovery_steps`` states in a row (0: manual
reset only).  Per-valve faults present then stay latched.
"""
from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

import numpy as np

from .parameters import check_fields, default


class Fault(enum.IntFlag):
    NONE = 0
    OVERCURRENT = 1
    TRACKING = 2
    HARD_LANDING = 4
    MISSED_LANDING = 8
    SENSOR = 16
    PLANT = 32
    STALE_STATE = 64


# Faults after which the driver must not drive the coil again (no safe close).
NO_ACTUATION = Fault.OVERCURRENT | Fault.SENSOR | Fault.PLANT | Fault.STALE_STATE


def fault_names(bits: int) -> list[str]:
    return [f.name for f in Fault if f and (int(bits) & int(f))]


@dataclass(frozen=True)
class SupervisorParams:
    """Fault levels; defaults and ranges from parameters.SCHEMA (supervisor.*)."""
    overcurrent_a: float = default('supervisor.overcurrent_a')     # A; 0 = the drive's current_limit (its trip)
    tracking_tol_m: float = default('supervisor.tracking_tol_m')   # m of lift
    tracking_debounce_steps: int = default('supervisor.tracking_debounce_steps')
    hard_landing_velocity: float = default('supervisor.hard_landing_velocity')  # m/s (the 0.3 m/s limit is per event)
    landing_timeout_s: float = default('supervisor.landing_timeout_s')   # s after the plan's end
    sensor_nan_steps: int = default('supervisor.sensor_nan_steps')    # 1 ms at 20 kHz: the observer bridges shorter
    stale_timeout_s: float = default('supervisor.stale_timeout_s')    # s wall clock (a loaded host can stall ~1 s)
    stale_recovery_steps: int = default('supervisor.stale_recovery_steps')   # latched states that clear it; 0 = never

    def __post_init__(self):
        check_fields(self, 'supervisor')


class Supervisor:
    def __init__(self, n_valves: int, params: SupervisorParams = SupervisorParams(), current_limit=100.0):
        from ctamd_interfaces.msg import ActuatorState    # (here: the module imports without ROS)
        self.no_plant_fault = ActuatorState.FAULT_NONE      # ActuatorState.fault of a valve without a plant fault
        self.n = int(n_valves)
        if params.overcurrent_a <= 0:
            params = dataclasses.replace(params, overcurrent_a=float(current_limit))
        self.params = params
        self.faults = np.zeros(self.n, dtype=np.int64)
        self.global_faults = 0
        self._track_count = np.zeros(self.n, dtype=int)
        self._nan_count = np.zeros(self.n, dtype=int)
        self.trip_counts = {f.name: 0 for f in Fault if f}
        self.last_state_time = None
        self._n_trips = 0
        self._latched_count = 0
        self.recoveries = 0
        self.log: list[str] = []      # human-readable trip lines (drained by the node)

    # -- state ----------------------------------------------------------------
    def faulted(self) -> np.ndarray:
        """Per valve: any fault (own or global) active."""
        return (self.faults != 0) | (self.global_faults != 0)

    def may_actuate(self) -> np.ndarray:
        """Per valve: the driver may still drive the coil (for a safe close)."""
        bits = self.faults | self.global_faults
        return (bits & int(NO_ACTUATION)) == 0

    def _trip(self, mask, fault: Fault, detail=''):
        mask = np.asarray(mask, dtype=bool)
        new = mask & ((self.faults & int(fault)) == 0)
        if new.any():
            self._n_trips += 1
            self.faults[new] |= int(fault)
            self.trip_counts[fault.name] += int(new.sum())
            self.log.append(f'{fault.name} on valves {np.nonzero(new)[0].tolist()} {detail}'.strip())
        return new

    # -- checks ---------------------------------------------------------------
    def check_step(self, current, in_transit, tracking_error, sensor_ok, plant_fault):
        """Per-step checks on one measurement; returns True when some valve newly faulted.

        current: measured A (NaN allowed where sensor_ok is False);
        tracking_error: m, finite; in_transit/sensor_ok: bool arrays;
        plant_fault: ActuatorState.FAULT_* code per valve.
        """
        p = self.params
        n_before = self._n_trips
        all_ok = bool(sensor_ok.all())
        cur = np.abs(current) if all_ok else np.where(sensor_ok, np.abs(current), 0.0)
        oc = cur > p.overcurrent_a
        if oc.any():
            self._trip(oc, Fault.OVERCURRENT, f'(> {p.overcurrent_a:g} A)')
        if not all_ok or self._nan_count.any():
            self._nan_count = np.where(sensor_ok, 0, self._nan_count + 1)
            bad = self._nan_count >= p.sensor_nan_steps
            if bad.any():
                self._trip(bad, Fault.SENSOR)
        pf = plant_fault != self.no_plant_fault
        if pf.any():
            self._trip(pf, Fault.PLANT)
        bad = in_transit & (np.abs(tracking_error) > p.tracking_tol_m)
        if bad.any() or self._track_count.any():
            self._track_count = np.where(bad, self._track_count + 1, 0)
            tr = self._track_count >= p.tracking_debounce_steps
            if tr.any():
                self._trip(tr, Fault.TRACKING, f'(tol {p.tracking_tol_m * 1e3:.2f} mm)')
        return self._n_trips != n_before

    def report_landing(self, mask, velocity):
        v = np.abs(np.asarray(velocity, dtype=float))
        return self._trip(np.asarray(mask, dtype=bool) & (v > self.params.hard_landing_velocity),
                          Fault.HARD_LANDING)

    def report_missed_landing(self, mask):
        return self._trip(mask, Fault.MISSED_LANDING)

    def heartbeat(self, now: float):
        """An actuator state arrived at (wall) time ``now``."""
        self.last_state_time = float(now)

    def check_stale(self, now: float) -> bool:
        """Call periodically with wall time; trips STALE_STATE, returns True when newly tripped."""
        if self.last_state_time is None or self.global_faults & Fault.STALE_STATE:
            return False
        if now - self.last_state_time > self.params.stale_timeout_s:
            self.global_faults |= int(Fault.STALE_STATE)
            self._n_trips += 1
            self.trip_counts['STALE_STATE'] += 1
            self.log.append(f'STALE_STATE: no actuator state for {now - self.last_state_time:.3f} s')
            return True
        return False

    def check_recovery(self, latched, sensor_ok, plant_fault) -> bool:
        """Per answered state while STALE_STATE is set: ``latched`` (at a contact, and idle), ``sensor_ok``
        and ``plant_fault`` per valve; True when STALE_STATE cleared (see the module's Recovery)."""
        need = self.params.stale_recovery_steps
        if not (self.global_faults & Fault.STALE_STATE) or need <= 0:
            return False
        healthy = (np.all(latched) and np.all(sensor_ok)
                   and np.all(np.asarray(plant_fault) == self.no_plant_fault))
        self._latched_count = self._latched_count + 1 if healthy else 0
        if self._latched_count < need:
            return False
        self.global_faults &= ~int(Fault.STALE_STATE)
        self._latched_count = 0
        self.recoveries += 1
        self.log.append(f'STALE_STATE recovered: every valve latched and healthy for {need} states')
        return True

    def reset(self) -> tuple[bool, str]:
        """Clear every fault (conditions still present trip again at the next check)."""
        had = fault_names(int(np.bitwise_or.reduce(self.faults)) | self.global_faults)
        self.faults[:] = 0
        self.global_faults = 0
        self._latched_count = 0
        self._track_count[:] = 0
        self._nan_count[:] = 0
        return True, ('cleared ' + ', '.join(had)) if had else 'no faults were active'

    def summary(self) -> str:
        bits = int(np.bitwise_or.reduce(self.faults)) | self.global_faults
        return ', '.join(fault_names(bits)) or 'OK'
