"""The integrator backends behind one interface: one control step of every valve.

A :class:`Stepper` turns one control step's voltage command into drive outputs,
integrates the plant's sub-steps, lets the over-current check trip valves
between sub-steps (the drive's outputs are then recomputed), and reads the
ideal sensors.  Two implementations, chosen by the ``backend`` config key:

- :class:`NumpyStepper` ('numpy', the reference): Plant.substep per sub-step,
  vectorised numpy;
- :class:`NumbaStepper` ('numba'): one compiled call per control step
  (ctamd_sim._kernel) running the same equations (ctamd_model.equations);
  valves with an event go through the compiled event integrator (the twin of
  Plant._event_step), latched valves at 0 V take the closed-form sub-step.

'auto' picks numba when it is installed and the torque shapes compile.  Both
use only the plant's and the drive's public state and methods.
"""
from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from ctamd_model import ParameterError, lift

from . import _kernel
from .drive import Drive
from .effects import Sensors
from .plant import FREE, MAX_EVENTS_PER_SUBSTEP, SEAT, STOP, Plant


class Stepper(Protocol):
    name: str

    def step(self, voltage, t0: float, tripped: np.ndarray, open_circuit: np.ndarray) -> tuple[np.ndarray, int]:
        """Integrate [t0, t0 + dt]; returns (applied voltage per valve averaged over the step,
        number of commands that were NaN, ±inf or over range)."""

    def measure(self, sensors: Sensors, band: float, armed_seat, armed_stop) -> tuple:
        """The encoder and velocity sensors (current without noise) and the landing arming flags
        (updated in place): (theta, omega, current, lift, seated, at_stop), fresh arrays."""


def make_stepper(backend: str, plant: Plant, drive: Drive, dt: float, substeps: int,
                 check_trip: Callable[[], bool]) -> Stepper:
    """The stepper for the ``backend`` key: 'numpy', 'numba' or 'auto'.

    check_trip(): run the over-current check on the plant's current; True when it tripped a
    valve (the drive's outputs change)."""
    ok = _kernel.available() and plant.fast
    if backend == 'numba' and not ok:
        raise ParameterError('sim config backend: numba requested but ' + (
            'numba is not installed' if not _kernel.available() else
            'only the sinusoidal torque shapes are compiled'))
    cls = NumpyStepper if backend == 'numpy' or not ok else NumbaStepper
    return cls(plant, drive, dt, substeps, check_trip)


class _Stepping:
    def __init__(self, plant: Plant, drive: Drive, dt: float, substeps: int, check_trip):
        self.plant, self.drive, self.dt, self.nsub, self.check_trip = plant, drive, dt, substeps, check_trip


class NumpyStepper(_Stepping):
    name = 'numpy'

    def step(self, voltage, t0, tripped, open_circuit):
        plant, drive, dt, nsub = self.plant, self.drive, self.dt, self.nsub
        h = dt / nsub
        cond = (~open_circuit).astype(float) if open_circuit.any() else None
        v, nclamp = drive.sanitize(voltage)
        V, cb, cc, sig = drive.outputs(v, tripped, open_circuit, t0, dt, nsub)
        pwm = drive.pwm
        for j in range(nsub):
            if pwm:
                plant.substep(t0 + j * h, h, V[j], cb[j], None if cc is None else cc[j], sig, cond)
            else:
                plant.substep(t0 + j * h, h, V, cb, cc, sig, cond)
            if self.check_trip():
                V, cb, cc, sig = drive.outputs(v, tripped, open_circuit, t0, dt, nsub)
        return (V.mean(axis=0) if pwm else V), nclamp

    def measure(self, sensors, band, armed_seat, armed_stop):
        pl = self.plant
        th = sensors.theta(pl.th)
        x = (pl.th - pl.th_seat) * (1.0 / (pl.th_stop - pl.th_seat))
        armed_seat |= x > band
        armed_stop |= x < 1.0 - band
        return th, sensors.omega(pl.om), pl.I.copy(), lift(pl.p, th), pl.latched == SEAT, pl.latched == STOP


class NumbaStepper(_Stepping):
    name = 'numba'

    def __init__(self, plant: Plant, drive: Drive, dt: float, substeps: int, check_trip):
        super().__init__(plant, drive, dt, substeps, check_trip)
        n = plant.n
        self._zeros = np.zeros(n)
        self._ones = np.ones(n)
        self._rows = None        # (V2, cb2, cc2, sig) of the zero-order hold, reused between steps
        self._dargs = None
        self.lat_c = _kernel.latched_coefficients(plant.P, dt / substeps)
        cap = n * substeps * MAX_EVENTS_PER_SUBSTEP       # every event one control step can hold
        self.imp, self.rel = np.zeros((cap, 4)), np.zeros((cap, 3))
        self.n_imp, self.n_rel = np.zeros(1, np.int64), np.zeros(1, np.int64)
        # compile (or load from numba's cache) now, not in the first step
        z = np.zeros(1)
        _kernel.run_substeps(0, 0, 0.0, 1e-6, z.copy(), z.copy(), z.copy(), np.zeros((0, 1)), np.zeros((0, 1)),
                             np.zeros((0, 1)), z, np.ones(1), np.full(1, -np.inf), np.ones(1),
                             np.zeros(1, np.int8), np.zeros(1, bool), np.zeros(1, bool), 1.0, plant.P, -1.0, 1.0,
                             self.lat_c, np.zeros(1, bool), 0.0, 0.0, 1.0, z.copy(), z.copy(), z.copy(),
                             self.imp, self.n_imp, self.rel, self.n_rel)

    def kernel_args(self, t0, V2, cb2, cc2, sig_a, cond_a, tripped):
        """The plant's part of run_substeps' arguments (also for ctamd_bringup's composed loop)."""
        plant = self.plant
        return (t0, self.dt / self.nsub, plant.th, plant.om, plant.I, V2, cb2, cc2, sig_a, cond_a, plant.gas_t0,
                plant.free, plant.latched, plant.stuck, tripped, self.drive.current_limit, plant.P, plant.th_seat,
                plant.th_stop, self.lat_c, plant.gas_armed, plant.gasA, plant.e, plant.latch_omega,
                plant.e_ohmic, plant.e_bus, plant.e_clamp, self.imp, self.n_imp, self.rel, self.n_rel)

    def drain_events(self):
        """The kernel's impacts and releases into the plant's logs (and its latched/gas flags)."""
        ni, nr = int(self.n_imp[0]), int(self.n_rel[0])
        if not (ni or nr):
            return
        plant = self.plant
        for t, i, side, om in self.imp[:ni].tolist():
            plant.impacts.append((t, int(i), int(side), om))
        for t, i, side in self.rel[:nr].tolist():
            plant.releases.append((t, int(i), int(side)))
        self.n_imp[0] = self.n_rel[0] = 0
        plant.any_latched = bool((plant.latched != FREE).any())
        if nr and plant.gasA:
            plant.gas_any = bool(np.any(plant.gas_t0 > -np.inf))

    def step(self, voltage, t0, tripped, open_circuit):
        cond = (~open_circuit).astype(float) if open_circuit.any() else None
        if self.drive.pwm:
            return self._step_pwm(voltage, t0, tripped, open_circuit, cond)
        return self._step_zoh(voltage, t0, tripped, open_circuit, cond)

    def _loop(self, arrays, sig, cond, t0, retrip):
        """Run the compiled sub-steps (events included); over-current trips go back through
        Python.  ``retrip()`` gives new (V2, cb2, cc2, sig_a, sig) after a trip.  Returns V2."""
        nsub = self.nsub
        V2, cb2, cc2, sig_a = arrays
        cond_a = self._ones if cond is None else cond
        j = 0
        while j < nsub:
            j, status = _kernel.run_substeps(j, nsub, *self.kernel_args(t0, V2, cb2, cc2, sig_a, cond_a,
                                                                        self._tripped))
            if status == _kernel.STATUS_DONE:
                break
            self.drain_events()
            if self.check_trip():     # STATUS_CHECK_TRIP
                V2, cb2, cc2, sig_a, sig = retrip()
            j += 1
        self.drain_events()
        return V2

    def _step_zoh(self, voltage, t0, tripped, oc, cond):
        """Averaged voltage: the drive and the sub-steps compiled, events and trips in Python."""
        drive, nsub, n = self.drive, self.nsub, self.plant.n
        v = np.ascontiguousarray(voltage, dtype=np.float64)
        if v.shape != (n,):
            raise ValueError(f'voltage must have shape ({n},), got {v.shape}')
        if self._rows is None:
            self._rows = (np.empty((nsub, n)), np.empty((nsub, n)), np.empty((nsub, n)), np.empty(n))
            self._dargs = None
        V2, cb2, cc2, sig_a = self._rows
        dargs = self._dargs
        if dargs is None or dargs[1] is not tripped or dargs[2] is not oc:
            dargs = self._dargs = (drive.s, tripped, oc, drive.sign, drive.lo, drive.hi, drive.single,
                                   drive.unipolar, drive.vbus, drive.vclamp, drive.OVER_RANGE_TOL * drive.vbus,
                                   V2, cb2, cc2, sig_a)
        nclamp = _kernel.drive_zoh(v, *dargs)
        sig = sig_a if (drive.unipolar or tripped.any()) else None
        self._tripped = tripped

        def retrip():   # an over-current trip changed the drive: recompute its outputs
            arrays = (np.empty((nsub, n)), np.empty((nsub, n)), np.empty((nsub, n)), np.empty(n))
            _kernel.drive_zoh(v, *dargs[:11], *arrays)
            return (*arrays, arrays[3])

        V2 = self._loop((V2, cb2, cc2, sig_a), sig, cond, t0, retrip)
        return V2[0].copy(), nclamp

    def _step_pwm(self, voltage, t0, tripped, oc, cond):
        """PWM: the drive in numpy (per sub-step fractions), the sub-steps compiled."""
        drive, nsub, n = self.drive, self.nsub, self.plant.n
        v, nclamp = drive.sanitize(voltage)
        V, cb, cc, sig = drive.outputs(v, tripped, oc, t0, self.dt, nsub)

        def rows(a):
            out = np.empty((nsub, n))
            out[:] = 0.0 if a is None else a
            return out

        def sig_array(sig):
            return self._zeros if sig is None else np.ascontiguousarray(sig, dtype=float)
        out = {'V': V}
        self._tripped = tripped

        def retrip():   # an over-current trip changed the drive: recompute its outputs
            V, cb, cc, sig = drive.outputs(v, tripped, oc, t0, self.dt, nsub)
            out['V'] = V
            return rows(V), rows(cb), rows(cc), sig_array(sig), sig

        self._loop((rows(V), rows(cb), rows(cc), sig_array(sig)), sig, cond, t0, retrip)
        return out['V'].mean(axis=0), nclamp

    def measure(self, sensors, band, armed_seat, armed_stop):
        pl = self.plant
        return _kernel.measure(pl.th, pl.om, pl.I, pl.latched, sensors.q, pl.p.r, pl.th_seat, pl.th_stop, band,
                               sensors.measure_velocity, armed_seat, armed_stop)
