"""EngineSim: the whole engine (every valve's plant, drive, sensors, faults, the crank)
stepped one control step at a time.  No rclpy: the sim node, the tests, the
benchmark and an in-process driver all use this same class.

Quick start::

    from ctamd_sim import EngineSim
    sim = EngineSim()                       # 16 valves, 20 kHz, model defaults
    m = sim.measurement                     # step 0
    for k in range(1000):
        v = np.zeros(sim.n_valves)          # V per valve, order = sim.valve_names
        m = sim.step(v)                     # -> Measurement of step k+1
    sim.impacts, sim.energy, sim.crank_angle_deg

Configuration: a mapping with the keys of :mod:`ctamd_sim.config` (nested or
dotted), or a YAML file (``EngineSim.from_yaml``) holding that mapping — a ROS
parameter file works too (its ``sim`` / ``/**`` ``ros__parameters``).
The actuator/drive model comes from ``suite`` (a ctamd_model SuiteParams) or
else from the config's ``model_file`` through ctamd_model.load_suite ('' = the
shipped defaults).  The integrator backend (``backend``) is a
:mod:`ctamd_sim.stepper`.

Determinism: the same config and the same voltage sequence give bit-identical
results (the sensor noise comes from a seeded Generator that reset() restarts).

With the numba backend a step without faults, gas force or PWM runs as one
compiled call (:func:`ctamd_sim._kernel.sim_step`: drive, sub-steps with their
events, crank, landings, sensors); ctamd_bringup's composed loop runs the same
kernel many steps at a time (``compiled_args``, ``compiled_measurement``).
Everything else takes the stepper and the Python bookkeeping below, which stay
the reference.
"""
from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ctamd_model import ParameterError, SuiteParams, default_model_file, landing_velocity, lift, load_suite

from ctamd_runtime.schema import SHARED, ConfigError, model_overrides, params_file_section

from . import config as _config
from .crank import Crank
from .drive import Drive
from .effects import GasTiming, Sensors
from .faults import FAULT_CODES, FAULT_NAMES, FAULT_OPEN_CIRCUIT, FAULT_STUCK, FaultState
from .faults import FAULT_OVERCURRENT_TRIP, FAULT_SENSOR_DROPOUT
from . import _kernel
from .plant import SEAT, Plant
from .stepper import make_stepper
from .valves import ValveLayout

# the config keys that start valves faulted, and their codes
INITIAL_FAULTS = (('faults.stuck', FAULT_STUCK), ('faults.open_circuit', FAULT_OPEN_CIRCUIT),
                  ('faults.sensor_dropout', FAULT_SENSOR_DROPOUT), ('faults.overcurrent_trip', FAULT_OVERCURRENT_TRIP))


__all__ = ['EngineSim', 'Measurement', 'ImpactEvent', 'TrueState', 'Energy', 'default_model_file', 'load_suite']


@dataclass(slots=True)
class Measurement:
    """What the sensors report at one step (arrays per valve, order = valve_names)."""
    step: int
    time: float                      # s, simulated
    theta_m: np.ndarray              # rad (encoder)
    omega_m: np.ndarray              # rad/s (NaN if not measured)
    current: np.ndarray              # A (with sensor noise)
    lift: np.ndarray                 # m, from the encoder angle
    voltage: np.ndarray              # V, the drive's applied (averaged) voltage over the last step
    seated: np.ndarray               # bool, latched on the seat
    at_stop: np.ndarray              # bool, latched on the open stop
    fault: np.ndarray                # uint8 FAULT_* per valve
    last_impact_velocity: np.ndarray  # m/s, |v| at the most recent landing (NaN before the first)
    impact_count: np.ndarray         # uint32 landings so far
    crank_angle_deg: float
    speed_rpm: float
    speed_command_rpm: float
    cycle: int


@dataclass(frozen=True)
class ImpactEvent:
    time: float          # s, simulated instant of contact
    step: int            # the control step during which it happened (k → k+1)
    valve: int           # index into valve_names
    name: str
    contact: str         # 'seat' | 'stop'
    velocity: float      # m/s, |r·ω| just before contact
    landing: bool        # first impact of an arrival (False: a bounce)


@dataclass
class TrueState:
    theta_m: np.ndarray
    omega_m: np.ndarray
    current: np.ndarray
    lift: np.ndarray
    latched: np.ndarray   # int8: -1 seat, 0 free, +1 stop


@dataclass
class Energy:
    """Per-valve integrals since reset(), J."""
    supply: np.ndarray   # ∫ V_bus·I_bus dt drawn from the bus (negative: net regeneration)
    clamp: np.ndarray    # burnt in the single-switch turn-off clamp
    ohmic: np.ndarray    # ∫ R·I² dt in the winding


class EngineSim:
    """Every valve of one engine plus the crank, stepped in fixed control steps."""

    def __init__(self, config: dict | None = None, suite: SuiteParams | None = None):
        cfg = _config.resolve(config)
        self.config = cfg
        self.suite = suite if suite is not None else load_suite(cfg['model_file'])
        self.layout = ValveLayout.from_config(cfg)
        n = self.layout.n
        self.n_valves = n
        self.dt = cfg['control_dt']
        self.substeps = cfg['substeps']
        dp = self.suite.drive
        over = {k: cfg[f'drive.{k}'] for k in ('topology', 'bus_voltage', 'current_limit', 'current_sign',
                                               'clamp_voltage') if cfg[f'drive.{k}']}
        self.drive_params = dataclasses.replace(dp, **over) if over else dp
        mm = {k: cfg[f'mismatch.{k}'] for k in ('Kc', 'Kt', 'R', 'L')}
        mj = cfg['mismatch.J']
        self.nominal = self.suite.actuator
        self.params = self.nominal.scaled(J=mj, m=mj, **mm)     # the plant's (mismatched) actuator
        self.drive = Drive(self.drive_params, n, cfg['drive.pwm'], cfg['drive.pwm_frequency'])
        self.plant = Plant(self.params, n, restitution=cfg['contact.restitution'],
                           latch_velocity=cfg['contact.latch_velocity'],
                           viscous=cfg['friction.viscous'], coulomb=cfg['friction.coulomb'],
                           coulomb_smoothing=cfg['friction.coulomb_smoothing'],
                           gas_force_peak=cfg['gas.force_peak'], gas_decay=cfg['gas.decay'])
        self.stepper = make_stepper(cfg['backend'], self.plant, self.drive, self.dt, self.substeps,
                                    self._check_trip)
        self.backend = self.stepper.name
        self.sensors = Sensors(n, cfg['sensors.encoder_bits'], cfg['sensors.current_noise'],
                               cfg['sensors.measure_velocity'], cfg['sensors.seed'])
        self.gas = GasTiming(self.layout.is_exhaust, self.layout.firing_tdc_deg,
                             cfg['gas.window_start_deg'], cfg['gas.window_end_deg'])
        self.gas_enabled = cfg['gas.force_peak'] > 0 and bool(self.layout.is_exhaust.any())
        self.gas_loads_seat = self.gas_enabled and bool(cfg['gas.loads_seat'])
        self.crank = Crank(cfg['crank.initial_speed_rpm'], cfg['crank.rate_limit'], cfg['crank.initial_angle_deg'])
        self.faults = FaultState(n)
        self._names_index = {nm: i for i, nm in enumerate(self.layout.names)}
        for key, code in INITIAL_FAULTS:
            for nm in cfg[key]:
                if nm not in self._names_index:
                    raise ParameterError(f'sim config {key}: unknown valve {nm!r}')
        self.reset()

    @classmethod
    def from_yaml(cls, path, suite: SuiteParams | None = None, node_name: str | None = None) -> 'EngineSim':
        """A YAML mapping of config keys, or a ROS params file: its ``/**`` section overlaid with
        the node's (``node_name``; default: ``sim``, the node's name).  Its
        ``model.*`` overrides apply on top of ``model_file``, as in the node."""
        doc = yaml.safe_load(Path(path).read_text()) or {}
        if any(isinstance(v, dict) and 'ros__parameters' in v for v in doc.values()):
            merged = params_file_section(doc, *([node_name] if node_name else ['sim']))
            # as in ROS: only the declared overrides (a torque shape comes with the model file)
            model = {k: v for k, v in merged.items() if k.startswith('model.') and k in SHARED}
            if suite is None and model:
                try:
                    overrides = model_overrides(SHARED.resolve(model))
                except ConfigError as e:
                    raise ParameterError(str(e)) from None
                suite = load_suite(merged.get('model_file', ''), overrides)
            doc = {k: v for k, v in merged.items() if k in _config.BY_NAME}
        return cls(doc, suite)

    # -- lifecycle -------------------------------------------------------------
    def reset(self):
        """Back to step 0: valves latched at their initial contact, I = 0, initial faults, crank."""
        cfg = self.config
        n = self.n_valves
        p = self.params
        self.step_index = 0
        self.plant.set_stuck(np.zeros(n, dtype=bool))
        seat = cfg['initial_position'] == 'seat'
        self.plant.set_state(p.theta_m_seat if seat else p.theta_m_stop, 0.0, 0.0)
        self.plant.reset_run()
        self.drive.reset()
        self.sensors.reset()
        self.gas.reset()
        self.crank.reset()
        self.faults.clear()
        self._codes = self.faults.codes()
        for key, code in INITIAL_FAULTS:
            for nm in cfg[key]:
                self._apply_fault(self._names_index[nm], code)
        self.impacts: deque[ImpactEvent] = deque(maxlen=cfg['impact_log_max'] or None)
        self.impact_total = 0
        self.last_landing_velocity = np.full(n, np.nan)
        self.landing_count = np.zeros(n, dtype=np.uint32)
        self._armed_seat = np.full(n, not seat)
        self._armed_stop = np.full(n, seat)
        self._applied = np.zeros(n)
        self.counters = {'clamped_commands': 0, 'overcurrent_trips': 0}
        self._prev = None
        self._measurement = self._measure()
        self._fast = _FastStep(self) if self.stepper.name == 'numba' else None
        return self._measurement

    # -- properties --------------------------------------------------------------
    @property
    def valve_names(self) -> tuple:
        return self.layout.names

    @property
    def valve_kinds(self) -> tuple:
        return self.layout.kinds

    @property
    def time(self) -> float:
        """Simulated time of the current step, s (= step_index·dt)."""
        return self.step_index * self.dt

    @property
    def measurement(self) -> Measurement:
        """The measurement of the current step (what step() last returned)."""
        return self._measurement

    @property
    def true_state(self) -> TrueState:
        pl = self.plant
        return TrueState(pl.th.copy(), pl.om.copy(), pl.I.copy(), lift(self.params, pl.th),
                         pl.latched.copy())

    @property
    def energy(self) -> Energy:
        pl = self.plant
        return Energy(pl.e_bus.copy(), pl.e_clamp.copy(), pl.e_ohmic.copy())

    @property
    def crank_angle_deg(self) -> float:
        return self.crank.angle_deg

    @property
    def engine_speed_rpm(self) -> float:
        return self.crank.speed_rpm

    @property
    def engine_cycle(self) -> int:
        return self.crank.cycle

    def set_speed_command(self, rpm: float):
        """The crank then moves its speed towards ``rpm`` at crank.rate_limit (rpm/s)."""
        self.crank.set_speed_command(rpm)

    @property
    def fault_codes(self) -> np.ndarray:
        return self.faults.codes()

    def set_fault(self, valve: str | int | None, fault: int | str) -> None:
        """Inject ``fault`` (FAULT_* code or name) on one valve (name/index) or all (None / '').

        FAULT_NONE clears every fault of the valve(s), including an over-current trip.
        Raises KeyError for an unknown valve, ValueError for an unknown fault.
        """
        code = FAULT_CODES[fault] if isinstance(fault, str) else int(fault)
        if code not in FAULT_NAMES:
            raise ValueError(f'unknown fault {fault!r}; known: {FAULT_NAMES}')
        if valve is None or valve == '':
            idx = slice(None)
        elif isinstance(valve, str):
            if valve not in self._names_index:
                raise KeyError(f'unknown valve {valve!r}')
            idx = self._names_index[valve]
        else:
            idx = int(valve)
            if not 0 <= idx < self.n_valves:
                raise KeyError(f'valve index {idx} out of range')
        self._apply_fault(idx, code)
        self._measurement.fault = self._codes

    def _apply_fault(self, idx, code):
        f = self.faults
        was_tripped = f.tripped.copy()
        f.set(idx, code)
        self.plant.set_stuck(f.stuck)
        self.plant.open_coils(f.open_circuit)
        untripped = was_tripped & ~f.tripped
        if untripped.any():
            self.drive.s[untripped] = self.drive.sign
        newly = f.tripped & ~was_tripped
        if newly.any():
            self.drive.trip(newly, self.plant.I)
        self._codes = f.codes()

    # -- stepping ------------------------------------------------------------
    def step(self, voltage) -> Measurement:
        """Integrate from step k to k+1 with ``voltage`` (V per valve) held over the step.

        NaN → 0 and ±inf / over-range values are clipped to what the drive can
        apply (counted in ``counters['clamped_commands']``).  Returns the
        Measurement of step k+1 (also ``self.measurement``).
        """
        fs = self._fast
        if fs is not None and fs.usable():
            v = np.ascontiguousarray(voltage, dtype=np.float64)
            if v.shape != (self.n_valves,):
                raise ValueError(f'voltage must have shape ({self.n_valves},), got {v.shape}')
            fs.begin()
            st = _kernel.sim_step(v, *fs.args())
            if st == _kernel.SIM_NOISE:
                self.sensors.refill()
                st = _kernel.sim_step(v, *fs.args())
            if st == _kernel.SIM_DONE:
                return fs.end()
        plant, f = self.plant, self.faults
        t0 = self.step_index * self.dt
        if self.gas_enabled:
            armed, cyc = self.gas.window(self.crank.angle_total_deg)
            plant.arm_gas(armed, self.gas_loads_seat)
        self._applied, nclamp = self.stepper.step(voltage, t0, f.tripped, f.open_circuit)
        if nclamp:
            self.counters['clamped_commands'] += nclamp
        self.crank.step(self.dt)
        self.step_index += 1
        if self.gas_enabled:
            started = plant.gas_started_since(t0)
            if started.any():
                self.gas.fired_cycle = np.where(started, cyc, self.gas.fired_cycle)
            plant.expire_gas(self.time)
        if plant.impacts:
            self._log_impacts()
        self._measurement = self._measure()
        return self._measurement

    def _check_trip(self) -> bool:
        """Over-current: trip (de-energise) every valve above the limit; True if any tripped now."""
        absI = np.abs(self.plant.I)
        limit = self.drive.current_limit
        if absI.max() <= limit:
            return False
        f = self.faults
        new = (absI > limit) & ~f.tripped & ~f.open_circuit
        if not new.any():
            return False
        self.counters['overcurrent_trips'] += int(np.count_nonzero(new))
        f.masks[FAULT_OVERCURRENT_TRIP] |= new
        self.drive.trip(new, self.plant.I)
        self._codes = f.codes()
        return True

    def compiled_args(self):
        """The arguments of _kernel.sim_step after the voltage (None: this sim steps in Python only),
        after ``compiled_begin()``; ``compiled_measurement()`` turns the kernel's state back into the
        sim's (for ctamd_bringup's composed loop)."""
        fs = self._fast
        return fs.args() if fs is not None and fs.usable() else None

    def compiled_begin(self):
        self._fast.begin()

    def compiled_measurement(self) -> Measurement:
        return self._fast.end()

    def run(self, voltages) -> list:
        """Step through a (steps, n_valves) voltage array; returns the Measurements."""
        return [self.step(v) for v in np.asarray(voltages, dtype=float)]

    def _log_impacts(self):
        names = self.layout.names
        k = self.step_index - 1
        # copy on write: earlier Measurements keep their own snapshot
        self.last_landing_velocity = self.last_landing_velocity.copy()
        self.landing_count = self.landing_count.copy()
        for (t, i, side, omc) in self.plant.impacts:
            vel = float(landing_velocity(self.params, omc))
            armed = self._armed_seat if side == SEAT else self._armed_stop
            landing = bool(armed[i])
            if landing:
                armed[i] = False
                self.last_landing_velocity[i] = vel
                self.landing_count[i] += 1
            self.impacts.append(ImpactEvent(float(t), k, i, names[i], 'seat' if side == SEAT else 'stop', vel, landing))
            self.impact_total += 1
        self.plant.impacts.clear()

    def _measure(self) -> Measurement:
        se = self.sensors
        th, om, cur, lift, seated, at_stop = self.stepper.measure(
            se, self.config['contact.bounce_band'], self._armed_seat, self._armed_stop)
        if se.sigma:
            cur = se.current(cur)
        drop = self.faults.dropout
        if self._prev is not None and drop.any():
            pv = self._prev
            th = np.where(drop, pv.theta_m, th)
            om = np.where(drop, pv.omega_m, om)
            cur = np.where(drop, pv.current, cur)
            lift = np.where(drop, pv.lift, lift)
            seated = np.where(drop, pv.seated, seated)
            at_stop = np.where(drop, pv.at_stop, at_stop)
        cr = self.crank
        m = Measurement(self.step_index, self.time, th, om, cur, lift, np.array(self._applied, dtype=float),
                        seated, at_stop, self._codes, self.last_landing_velocity,
                        self.landing_count, cr.angle_deg, cr.speed_rpm, cr.speed_command_rpm, cr.cycle)
        self._prev = m
        return m


class _FastStep:
    """EngineSim's compiled step: the kernel's buffers and the sync with the sim's Python state."""

    def __init__(self, sim: EngineSim):
        self.sim = sim
        n = sim.n_valves
        st = sim.stepper
        self.m_th, self.m_om, self.m_cur, self.m_lift = (np.zeros(n) for _ in range(4))
        self.m_seat, self.m_stop = np.zeros(n, bool), np.zeros(n, bool)
        self.applied = np.zeros(n)
        self.si = np.zeros(1, np.int64)
        self.crank = np.zeros(4)
        self.counters = np.zeros(1, np.int64)
        cap = st.imp.shape[0] + 256 * n
        self.ilog, self.n_ilog = np.zeros((cap, 6)), np.zeros(1, np.int64)
        self.rlog, self.n_rlog = np.zeros((cap, 3)), np.zeros(1, np.int64)
        self.backup = np.zeros((8, n))
        self._last_m = None

    def usable(self) -> bool:
        sim = self.sim
        return not sim.drive.pwm and not sim.gas_enabled and not sim._codes.any()

    def begin(self):
        """The sim's state into the kernel's arrays (unless the kernel's own last step left it)."""
        sim, m, cr = self.sim, self.sim._measurement, self.sim.crank
        if m is self._last_m and sim.step_index == self.si[0]:
            self.crank[2:] = cr.speed_command_rpm, cr.rate_limit
            return
        self.m_th[:], self.m_om[:], self.m_cur[:], self.m_lift[:] = m.theta_m, m.omega_m, m.current, m.lift
        self.m_seat[:], self.m_stop[:] = m.seated, m.at_stop
        self.applied[:] = m.voltage
        # copy on write, as _log_impacts: earlier Measurements keep their own snapshot
        sim.last_landing_velocity = sim.last_landing_velocity.copy()
        sim.landing_count = sim.landing_count.copy()
        self.si[0] = sim.step_index
        self.crank[:] = cr.speed_rpm, cr.angle_total_deg, cr.speed_command_rpm, cr.rate_limit

    def args(self):
        sim, st, pl, dr, se = self.sim, self.sim.stepper, self.sim.plant, self.sim.drive, self.sim.sensors
        n = sim.n_valves
        if st._rows is None:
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
                sim.landing_count, self.ilog, self.n_ilog, self.rlog, self.n_rlog, se.q,
                sim.config['contact.bounce_band'], se.measure_velocity, se.sigma, se.noise, se.noise_row,
                self.m_th, self.m_om, self.m_cur, self.m_lift, self.m_seat, self.m_stop, self.applied, self.counters,
                self.backup)

    def end(self) -> Measurement:
        """The kernel's steps into the sim: step, crank, counters, impact log, a fresh Measurement."""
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
        pl = sim.plant
        if nr:
            pl.releases.extend((t, int(i), int(side)) for t, i, side in self.rlog[:nr].tolist())
            self.n_rlog[0] = 0
        if ni or nr:
            pl.any_latched = bool((pl.latched != 0).any())
        sim._applied = self.applied.copy()
        m = Measurement(sim.step_index, sim.time, self.m_th.copy(), self.m_om.copy(), self.m_cur.copy(),
                        self.m_lift.copy(), self.applied.copy(), self.m_seat.copy(), self.m_stop.copy(), sim._codes,
                        sim.last_landing_velocity.copy(), sim.landing_count.copy(), cr.angle_deg, cr.speed_rpm,
                        cr.speed_command_rpm, cr.cycle)
        sim._measurement = sim._prev = self._last_m = m
        return m
