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
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np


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
    overcurrent_a: float = 110.0          # A (default drive limit 100 A + 10 %)
    tracking_tol_m: float = 1.0e-3        # m of lift
    tracking_debounce_steps: int = 3
    hard_landing_velocity: float = 0.6    # m/s (a fault; the 0.3 m/s limit is reported per event)
    landing_timeout_s: float = 1.0e-3     # s after the plan's end
    sensor_nan_steps: int = 20            # 1 ms at 20 kHz: the observer predicts through shorter gaps
    stale_timeout_s: float = 0.5          # s wall clock without an actuator state

    def __post_init__(self):
        for n in ('overcurrent_a', 'tracking_tol_m', 'hard_landing_velocity', 'landing_timeout_s',
                  'stale_timeout_s'):
            v = getattr(self, n)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f'SupervisorParams.{n} must be finite and > 0, got {v!r}')
        for n in ('tracking_debounce_steps', 'sensor_nan_steps'):
            if int(getattr(self, n)) < 1:
                raise ValueError(f'SupervisorParams.{n} must be >= 1')


class Supervisor:
    def __init__(self, n_valves: int, params: SupervisorParams = SupervisorParams()):
        self.n = int(n_valves)
        self.params = params
        self.faults = np.zeros(self.n, dtype=np.int64)
        self.global_faults = 0
        self._track_count = np.zeros(self.n, dtype=int)
        self._nan_count = np.zeros(self.n, dtype=int)
        self.trip_counts = {f.name: 0 for f in Fault if f}
        self.last_state_time = None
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
            self.faults[new] |= int(fault)
            self.trip_counts[fault.name] += int(new.sum())
            self.log.append(f'{fault.name} on valves {np.nonzero(new)[0].tolist()} {detail}'.strip())
        return new

    # -- checks ---------------------------------------------------------------
    def check_step(self, current, in_transit, tracking_error, sensor_ok, plant_fault):
        """Per-step checks on one measurement; returns the mask of valves newly faulted."""
        p = self.params
        before = self.faults.copy()
        cur = np.asarray(current, dtype=float)
        sensor_ok = np.asarray(sensor_ok, dtype=bool)
        self._trip(sensor_ok & (np.abs(np.nan_to_num(cur)) > p.overcurrent_a), Fault.OVERCURRENT)
        self._nan_count = np.where(sensor_ok, 0, self._nan_count + 1)
        self._trip(self._nan_count >= p.sensor_nan_steps, Fault.SENSOR)
        self._trip(np.asarray(plant_fault) != 0, Fault.PLANT)
        err = np.abs(np.nan_to_num(np.asarray(tracking_error, dtype=float)))
        bad = np.asarray(in_transit, dtype=bool) & (err > p.tracking_tol_m)
        self._track_count = np.where(bad, self._track_count + 1, 0)
        self._trip(self._track_count >= p.tracking_debounce_steps, Fault.TRACKING,
                   f'(tol {p.tracking_tol_m * 1e3:.2f} mm)')
        return self.faults != before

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
            self.trip_counts['STALE_STATE'] += 1
            self.log.append(f'STALE_STATE: no actuator state for {now - self.last_state_time:.3f} s')
            return True
        return False

    def reset(self) -> tuple[bool, str]:
        """Clear every fault (conditions still present trip again at the next check)."""
        had = fault_names(int(np.bitwise_or.reduce(self.faults)) | self.global_faults)
        self.faults[:] = 0
        self.global_faults = 0
        self._track_count[:] = 0
        self._nan_count[:] = 0
        return True, ('cleared ' + ', '.join(had)) if had else 'no faults were active'

    def summary(self) -> str:
        bits = int(np.bitwise_or.reduce(self.faults)) | self.global_faults
        return ', '.join(fault_names(bits)) or 'OK'
