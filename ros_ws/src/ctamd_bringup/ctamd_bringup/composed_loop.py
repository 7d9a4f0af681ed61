"""Driver and plant in one compiled loop: many control steps per call, Python only per event.

    loop = ComposedLoop(driver_core, engine_sim)
    done = loop.advance(2000)          # steps done (fewer: it stopped after a step that finished events)
    driver_core.pop_events(); engine_sim.measurement; loop.samples()

Each step is ``v = driver_core.step(m); m = engine_sim.step(v)`` — the plain
loop of the separate nodes — with both halves compiled and joined in memory:
the driver's step is :func:`ctamd_driver.compiled.driver_step`, the plant's
:func:`ctamd_sim._kernel.sim_step` (drive, RK4 sub-steps with located events,
crank, landings, sensors), the same kernels DriverCore.step and the sim's
numba stepper run.  Python runs between calls only: the driver's per-event
work (EventMetrics of finished transitions, labels of started ones, counters,
log lines: :meth:`ctamd_driver.stepping.CompiledStep.drain`), the sim's impact
log, a fresh Measurement.  A step either kernel cannot take (the driver's
checks: faults, trips, sensor NaN, learning; the sim's: faults, gas force,
PWM, an over-current trip) runs as the plain loop's step, so the results are
the plain loop's whatever happens.

``advance(n)`` returns after ``n`` steps, or (``stop_on_events``) after the
first step that finished a transition, so a caller can publish the event at
its step.  ``samples()`` gives the measurement and the driver's output every
``decimation`` steps (for decimated topics) since the last call.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from ctamd_driver import compiled as dk
from ctamd_driver.driver_core import EngineInput
from ctamd_model.jit import FINGERPRINT as MODEL_FINGERPRINT
from ctamd_model.jit import available, njit
from ctamd_sim import _kernel as sk
from ctamd_sim.engine_sim import Measurement

DONE, DRIVER_FALLBACK, SIM_FALLBACK, EVENT, DRIVER_LOG_FULL, SIM_LOG_FULL, SIM_NOISE = range(7)
SAMPLE_FIELDS = ('step', 'time', 'crank_angle_deg', 'speed_rpm')       # scalar columns of a sample row

# numba's cache sees only this file: the kernels it calls are in the fingerprint
_FINGERPRINT = int(hashlib.sha256(b''.join(
    f.read_bytes() for pkg in (dk, sk) for f in sorted(Path(pkg.__file__).parent.glob('*.py')))).hexdigest()[:15], 16)
_FINGERPRINT ^= MODEL_FINGERPRINT


def _build(fingerprint):
    driver_step, sim_step = dk.driver_step, sk.sim_step

    @njit(cache=True)
    def run(n_steps, stop_on_events, C, K, P, dargs, next_due, sargs, si, crank, m_th, m_cur, m_seat, m_stop,
            applied, pfault, land_count, last_v, dt, out_v, log, n_log, decim, smp, smp_v, n_smp):
        """Up to n_steps composed steps; returns (steps done, DONE | EVENT | a reason to return)."""
        if fingerprint == 0:
            return 0, DONE
        for k in range(n_steps):
            t = si[0] * dt
            ang = crank[1]
            n0 = n_log[0]
            st = driver_step(C, K, P, t, m_th, m_cur, m_seat, m_stop, applied, pfault, land_count, last_v,
                             ang % 720.0, crank[0], int(ang // 720.0), *dargs, next_due)
            if st == dk.STEP_FALLBACK:
                return k, DRIVER_FALLBACK
            if st == dk.STEP_LOG_FULL:
                return k, DRIVER_LOG_FULL
            if decim > 0 and si[0] % decim == 0 and n_smp[0] < smp.shape[0]:
                w = n_smp[0]
                smp[w, 0], smp[w, 1], smp[w, 2], smp[w, 3] = si[0], t, ang % 720.0, crank[0]
                for i in range(out_v.shape[0]):
                    smp_v[w, 0, i], smp_v[w, 1, i], smp_v[w, 2, i] = m_th[i], m_cur[i], out_v[i]
                n_smp[0] = w + 1
            ss = sim_step(out_v, *sargs)
            if ss == sk.SIM_TRIP:
                return k, SIM_FALLBACK          # this step's driver half is done
            if ss == sk.SIM_LOG_FULL:           # (the driver's half is done: the caller completes the
                return k, SIM_LOG_FULL          #  step with EngineSim.step, see advance)
            if ss == sk.SIM_NOISE:
                return k, SIM_NOISE
            if stop_on_events:
                for e in range(n0, n_log[0]):
                    if log[e, 0] == dk.LOG_FINISH:
                        return k + 1, EVENT
        return n_steps, DONE

    return run


_run = _build(_FINGERPRINT) if available() else None


class ComposedLoop:
    def __init__(self, driver_core, engine_sim, decimation: int = 0, max_samples: int = 4096):
        if list(driver_core.names) != list(engine_sim.valve_names):
            raise ValueError('ComposedLoop: the driver and the sim must list the same valves in the same order')
        self.core, self.sim = driver_core, engine_sim
        n = self.n = engine_sim.n_valves
        self.decimation = int(decimation)
        self.pfault = np.zeros(n, np.int64)
        self.smp = np.zeros((max_samples, len(SAMPLE_FIELDS)))
        self.smp_v = np.zeros((max_samples, 3, n))
        self.n_smp = np.zeros(1, np.int64)
        self.compiled_steps = 0
        self.python_steps = 0

    # -- when the compiled loop may run ---------------------------------------------------
    def usable(self) -> bool:
        sim, k = self.sim, self.core.compiled
        return (_run is not None and k is not None and sim._fast is not None and sim._fast.usable()
                and k.usable())

    # -- stepping ----------------------------------------------------------------------------
    def _python_step(self):
        """One step of the plain loop."""
        v = self.core.step(self.sim.measurement)
        self.sim.step(v)
        self.python_steps += 1

    def _after(self, m):
        """The driver's per-event work and what it knows of the last measurement."""
        core = self.core
        core.compiled.drain()
        core._last_seated, core._last_at_stop = m.seated, m.at_stop

    def advance(self, n_steps: int, stop_on_events: bool = True) -> int:
        """Up to ``n_steps`` steps; returns the steps done (see the module doc)."""
        done = 0
        core, sim = self.core, self.sim
        while done < n_steps:
            if not self.usable():
                n_ev = len(core.events)
                self._python_step()
                done += 1
                if stop_on_events and len(core.events) > n_ev:
                    break
                continue
            k, fs = core.compiled, sim._fast
            k.to_kernel()
            sim.compiled_begin()
            k._i_m = fs.m_cur
            self.pfault[:] = sim._codes
            se = sim.sensors
            while se.sigma and se.noise.shape[0] - se.noise_row[0] < min(n_steps - done, 16 * se.NOISE_BLOCK):
                se.refill()
            m_step = sim.step_index
            steps, why = _run(n_steps - done, stop_on_events, k.C, k.K, k.P, k.state_args(),
                              core.throttle.next_due, sim.compiled_args(), fs.si, fs.crank, fs.m_th, fs.m_cur,
                              fs.m_seat, fs.m_stop, fs.applied, self.pfault, sim.landing_count,
                              sim.last_landing_velocity, sim.dt, k.out[dk.OUT_V], k.log, k.n_log, self.decimation,
                              self.smp, self.smp_v, self.n_smp)
            self.compiled_steps += steps
            done += steps
            m = sim.compiled_measurement()
            self._after(m)
            if steps:   # the engine (DriverCore._engine_at's), one step on: what the next step sees
                core._engine = EngineInput(m.crank_angle_deg, m.speed_rpm, m.cycle, m.step)
            if why == EVENT:
                break
            if why in (SIM_FALLBACK, SIM_LOG_FULL, SIM_NOISE):
                # the driver's half of this step ran compiled: the plant's half in Python
                v = k.out[dk.OUT_V].copy()
                core.state = k.state(m_step + steps, sim.time, m.seated, m.at_stop)
                core.last_voltage = core.state['output_voltage']
                n_ev = len(core.events)
                sim.step(v)
                done += 1
                if stop_on_events and len(core.events) > n_ev:
                    break
            elif why == DRIVER_FALLBACK:
                n_ev = len(core.events)
                self._python_step()
                done += 1
                if stop_on_events and len(core.events) > n_ev:
                    break
        if self.compiled_steps and core.compiled is not None and core.compiled.owner == 'kernel':
            m = sim.measurement
            core.state = core.compiled.state(m.step - 1, m.time - sim.dt, m.seated, m.at_stop)
        return done

    @property
    def measurement(self) -> Measurement:
        """The latest Measurement (what the next step answers)."""
        return self.sim.measurement

    def samples(self):
        """(rows, per-valve) of the decimated samples since the last call: rows[:, SAMPLE_FIELDS], per-valve
        [:, (theta_m, current, voltage command), valve] at the steps where step % decimation == 0."""
        k = int(self.n_smp[0])
        self.n_smp[0] = 0
        return self.smp[:k].copy(), self.smp_v[:k].copy()
