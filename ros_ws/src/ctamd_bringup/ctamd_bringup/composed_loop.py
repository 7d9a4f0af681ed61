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
from ctamd_sim.engine_sim import ImpactEvent, Measurement
from ctamd_sim.plant import SEAT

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
        self.m_th, self.m_om, self.m_cur, self.m_lift = (np.zeros(n) for _ in range(4))
        self.m_seat, self.m_stop = np.zeros(n, bool), np.zeros(n, bool)
        self.applied = np.zeros(n)
        self.pfault = np.zeros(n, np.int64)
        self.si = np.zeros(1, np.int64)
        self.crank = np.zeros(4)
        self.counters = np.zeros(1, np.int64)
        cap = engine_sim.stepper.imp.shape[0] + 256 * n if hasattr(engine_sim.stepper, 'imp') else 1
        self.ilog, self.n_ilog = np.zeros((cap, 6)), np.zeros(1, np.int64)
        self.rlog, self.n_rlog = np.zeros((cap, 3)), np.zeros(1, np.int64)
        self.backup = np.zeros((8, n))
        self.smp = np.zeros((max_samples, len(SAMPLE_FIELDS)))
        self.smp_v = np.zeros((max_samples, 3, n))
        self.n_smp = np.zeros(1, np.int64)
        self.compiled_steps = 0
        self.python_steps = 0
        self._last_m = None

    # -- when the compiled loop may run ---------------------------------------------------
    def usable(self) -> bool:
        sim, k = self.sim, self.core.compiled
        return (_run is not None and k is not None and sim.backend == 'numba' and not sim.drive.pwm
                and not sim.gas_enabled and not sim._codes.any() and k.usable())

    def _sync_in(self):
        """The sim's state into the loop's arrays (the Measurement's arrays are not touched)."""
        sim, m = self.sim, self.sim.measurement
        cr = sim.crank
        if m is self._last_m and sim.step_index == self.si[0]:     # nothing stepped the sim since
            self.crank[2:] = cr.speed_command_rpm, cr.rate_limit
            return
        self.m_th[:], self.m_om[:], self.m_cur[:], self.m_lift[:] = m.theta_m, m.omega_m, m.current, m.lift
        self.m_seat[:], self.m_stop[:] = m.seated, m.at_stop
        self.applied[:] = m.voltage
        self.pfault[:] = m.fault
        # copy on write, as EngineSim._log_impacts: earlier Measurements keep their own snapshot
        sim.last_landing_velocity = sim.last_landing_velocity.copy()
        sim.landing_count = sim.landing_count.copy()
        self.si[0] = sim.step_index
        self.crank[:] = cr.speed_rpm, cr.angle_total_deg, cr.speed_command_rpm, cr.rate_limit

    def _sim_args(self):
        sim, st, pl, dr, se = self.sim, self.sim.stepper, self.sim.plant, self.sim.drive, self.sim.sensors
        if st._rows is None:
            n = self.n
            st._rows = (np.empty((st.nsub, n)), np.empty((st.nsub, n)), np.empty((st.nsub, n)), np.empty(n))
        V2, cb2, cc2, sig_a = st._rows
        f = sim.faults
        oc = f.open_circuit
        cond = st._ones if not oc.any() else (~oc).astype(float)
        return (dr.s, f.tripped, oc, dr.sign, dr.lo, dr.hi, dr.single, dr.unipolar, dr.vbus, dr.vclamp,
                dr.OVER_RANGE_TOL * dr.vbus, V2, cb2, cc2, sig_a, cond, pl.gas_t0, pl.free, pl.latched, pl.stuck,
                dr.current_limit, pl.P, pl.th_seat, pl.th_stop, st.lat_c, pl.gas_armed, pl.gasA, pl.e, pl.latch_omega,
                pl.th, pl.om, pl.I, pl.e_ohmic, pl.e_bus, pl.e_clamp, st.imp, st.n_imp, st.rel, st.n_rel, st.nsub,
                sim.dt, self.crank, self.si, pl.p.r, sim._armed_seat, sim._armed_stop, sim.last_landing_velocity,
                sim.landing_count, self.ilog, self.n_ilog, self.rlog, self.n_rlog, se.q, sim.config['contact.bounce_band'],
                se.measure_velocity, se.sigma, se.noise, se.noise_row, self.m_th, self.m_om, self.m_cur, self.m_lift,
                self.m_seat, self.m_stop, self.applied, self.counters, self.backup)

    def _sync_out(self):
        """The loop's arrays back into the sim (step, crank, impacts, the Measurement) and the driver."""
        sim = self.sim
        sim.step_index = int(self.si[0])
        cr = sim.crank
        cr.speed_rpm, cr.angle_total_deg = float(self.crank[0]), float(self.crank[1])
        if self.counters[0]:
            sim.counters['clamped_commands'] += int(self.counters[0])
            self.counters[0] = 0
        ni = int(self.n_ilog[0])
        if ni:
            names = sim.layout.names
            for t, k, i, side, vel, landing in self.ilog[:ni].tolist():
                i = int(i)
                sim.impacts.append(ImpactEvent(t, int(k), i, names[i], 'seat' if side == SEAT else 'stop', vel,
                                               bool(landing)))
            sim.impact_total += ni
            self.n_ilog[0] = 0
        nr = int(self.n_rlog[0])
        if nr:
            sim.plant.releases.extend((t, int(i), int(side)) for t, i, side in self.rlog[:nr].tolist())
            self.n_rlog[0] = 0
        pl = sim.plant
        pl.any_latched = bool((pl.latched != 0).any())
        sim._applied = self.applied.copy()
        m = Measurement(sim.step_index, sim.time, self.m_th.copy(), self.m_om.copy(), self.m_cur.copy(),
                        self.m_lift.copy(), self.applied.copy(), self.m_seat.copy(), self.m_stop.copy(), sim._codes,
                        sim.last_landing_velocity.copy(), sim.landing_count.copy(), cr.angle_deg, cr.speed_rpm,
                        cr.speed_command_rpm, cr.cycle)
        sim._measurement = sim._prev = self._last_m = m
        core = self.core
        k = core.compiled
        k.drain()
        core._last_seated, core._last_at_stop = m.seated, m.at_stop
        return m

    # -- stepping ----------------------------------------------------------------------------
    def _python_step(self):
        """One step of the plain loop."""
        v = self.core.step(self.sim.measurement)
        self.sim.step(v)
        self.python_steps += 1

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
            k = core.compiled
            k.to_kernel()
            self._sync_in()
            k._i_m = self.m_cur
            se = sim.sensors
            while se.sigma and se.noise.shape[0] - se.noise_row[0] < min(n_steps - done, 16 * se.NOISE_BLOCK):
                se.refill()
            m_step = sim.step_index
            steps, why = _run(n_steps - done, stop_on_events, k.C, k.K, k.P, k.state_args(),
                              core.throttle.next_due, self._sim_args(), self.si, self.crank, self.m_th, self.m_cur,
                              self.m_seat, self.m_stop, self.applied, self.pfault, sim.landing_count,
                              sim.last_landing_velocity, sim.dt, k.out[dk.OUT_V], k.log, k.n_log, self.decimation,
                              self.smp, self.smp_v, self.n_smp)
            self.compiled_steps += steps
            done += steps
            m = self._sync_out()
            if steps:   # the engine (DriverCore._engine_at's), one step on: what the next step sees
                core._engine = EngineInput(m.crank_angle_deg, m.speed_rpm, m.cycle, m.step)
            if why == EVENT:
                break
            if why in (SIM_FALLBACK, SIM_LOG_FULL, SIM_NOISE):
                # the driver's half of this step ran compiled: the plant's half in Python
                v = k.out[dk.OUT_V].copy()
                core.state = k.state(m_step + steps, sim.time, sim.measurement.seated, sim.measurement.at_stop)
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
            elif why == DRIVER_LOG_FULL:
                continue
        if self.compiled_steps and self.core.compiled is not None and self.core.compiled.owner == 'kernel':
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
