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
parameter file works too (its ``sim_node`` / ``/**`` ``ros__parameters``).
The actuator/drive model comes from ``suite`` (a ctamd_model SuiteParams) or
else from the config's ``model_file`` ('' = ctamd_model's config/actuator.yaml).

Determinism: the same config and the same voltage sequence give bit-identical
results (the sensor noise comes from a seeded Generator that reset() restarts).
"""
from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ctamd_model import ParameterError, SuiteParams, lift

from ctamd_runtime.schema import SHARED, ConfigError, model_overrides, params_file_section

from . import config as _config
from .crank import Crank
from .drive import Drive
from .effects import GasTiming, Sensors
from .faults import FAULT_CODES, FAULT_NAMES, FAULT_OPEN_CIRCUIT, FAULT_STUCK, FaultState
from .faults import FAULT_OVERCURRENT_TRIP, FAULT_SENSOR_DROPOUT
from .plant import SEAT, STOP, Plant
from .valves import ValveLayout

# the config keys that start valves faulted, and their codes
INITIAL_FAULTS = (('faults.stuck', FAULT_STUCK), ('faults.open_circuit', FAULT_OPEN_CIRCUIT),
                  ('faults.sensor_dropout', FAULT_SENSOR_DROPOUT), ('faults.overcurrent_trip', FAULT_OVERCURRENT_TRIP))


def default_model_file() -> str:
    """Path of ctamd_model's config/actuator.yaml (installed share dir, else source tree), or ''."""
    try:
        from ament_index_python.packages import get_package_share_directory
        p = Path(get_package_share_directory('ctamd_model')) / 'config' / 'actuator.yaml'
        if p.is_file():
            return str(p)
    except Exception:   # not installed / no ament index: fall through
        pass
    import ctamd_model
    p = Path(ctamd_model.__file__).resolve().parent.parent / 'config' / 'actuator.yaml'
    return str(p) if p.is_file() else ''


def load_suite(model_file: str = '', overrides: dict | None = None) -> SuiteParams:
    """The model file ('' = ctamd_model's), with ``overrides`` ({'drive': {'bus_voltage': 36.0}}) on top."""
    path = model_file or default_model_file()
    suite = SuiteParams.from_yaml(path) if path else SuiteParams()
    for section, values in (overrides or {}).items():
        try:
            suite = dataclasses.replace(suite, **{section: dataclasses.replace(getattr(suite, section), **values)})
        except (AttributeError, TypeError) as e:
            raise ParameterError(f'model override {section}: {e}') from None
    return suite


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
        self.backend = self._choose_backend(cfg['backend'])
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

    def _choose_backend(self, want):
        from . import _kernel
        ok = _kernel.available() and self.plant.fast
        if want == 'numba' and not ok:
            raise ParameterError('sim config backend: numba requested but ' + (
                'numba is not installed' if not _kernel.available() else
                'only the sinusoidal torque shapes are compiled'))
        self._kmeasure = None
        if want == 'numpy' or not ok:
            return 'numpy'
        pl = self.plant
        self._kP = np.array([pl.pp, pl.kt, pl.kc2, pl.R, pl.invL, pl.invJ, pl.visc, pl.coul, pl.inv_ws,
                             pl.gasA, pl.inv_tau])
        n = self.n_valves
        self._kev = np.zeros(n, dtype=bool)
        self._kq = np.zeros(n)
        self._kw = np.zeros(n)
        self._kzeros = np.zeros(n)
        self._kones = np.ones(n)
        self._kV2 = None
        from ._kernel import STATUS_DONE, STATUS_EVENTS, drive_zoh, measure, run_substeps
        assert (STATUS_DONE, STATUS_EVENTS) == (0, 1)
        self._kmeasure, self._kdrive, self._krun = measure, drive_zoh, run_substeps   # no per-step imports
        self._kdargs = None
        z = np.zeros(1)
        run_substeps(0, 0, 0.0, 1e-6, z.copy(), z.copy(), z.copy(), np.zeros((0, 1)), np.zeros((0, 1)),
                     np.zeros((0, 1)), z, np.ones(1), np.full(1, -np.inf), np.ones(1), np.zeros(1, np.int8),
                     np.zeros(1, bool), np.zeros(1, bool), 1.0, self._kP, -1.0, 1.0, np.zeros(1, bool),
                     z.copy(), z.copy(), z.copy())
        return 'numba'

    @classmethod
    def from_yaml(cls, path, suite: SuiteParams | None = None, node_name: str | None = None) -> 'EngineSim':
        """A YAML mapping of config keys, or a ROS params file: its ``/**`` section overlaid with
        the node's (``node_name``; default: ``sim_node`` and ``sim``, the bringup's name).  Its
        ``model.*`` overrides apply on top of ``model_file``, as in the node."""
        doc = yaml.safe_load(Path(path).read_text()) or {}
        if any(isinstance(v, dict) and 'ros__parameters' in v for v in doc.values()):
            merged = params_file_section(doc, *([node_name] if node_name else ['sim_node', 'sim']))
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
        if f.open_circuit.any():
            self.plant.I = np.where(f.open_circuit, 0.0, self.plant.I)
        untripped = was_tripped & ~f.tripped
        if untripped.any():
            self.drive.s[untripped] = self.drive.sign
        newly = f.tripped & ~was_tripped
        if newly.any():
            self.drive.trip(newly, self.plant.I)
        self._codes = f.codes()

    # -- stepping ------------------------------------------------------------
    def _load_seats(self, armed):
        """gas.loads_seat: a closed exhaust valve inside its window carries the full gas force
        (gas_t0 = +inf, see Plant) until it leaves the seat; outside the window it carries none."""
        plant = self.plant
        held = armed & (plant.latched == SEAT)
        g = plant.gas_t0
        if held.any() or np.any(g == np.inf):
            plant.gas_t0 = np.where(held, np.inf, np.where(g == np.inf, -np.inf, g))
            plant.gas_any = bool(np.any(plant.gas_t0 > -np.inf))

    def step(self, voltage) -> Measurement:
        """Integrate from step k to k+1 with ``voltage`` (V per valve) held over the step.

        NaN → 0 and ±inf / over-range values are clipped to what the drive can
        apply (counted in ``counters['clamped_commands']``).  Returns the
        Measurement of step k+1 (also ``self.measurement``).
        """
        drive, plant, f = self.drive, self.plant, self.faults
        dt, nsub = self.dt, self.substeps
        h = dt / nsub
        t0 = self.step_index * dt
        if self.gas_enabled:
            armed, cyc = self.gas.window(self.crank.angle_total_deg)
            plant.gas_armed = armed
            if self.gas_loads_seat:
                self._load_seats(armed)
        tripped, oc = f.tripped, f.open_circuit
        any_oc = bool(oc.any())
        cond = (~oc).astype(float) if any_oc else None
        pwm = drive.pwm
        limit = drive.current_limit
        if self.backend == 'numba' and not pwm:
            V = self._step_compiled_zoh(voltage, oc, cond, t0, h, nsub, limit)
        elif self.backend == 'numba':
            v, nclamp = drive.sanitize(voltage)
            self.counters['clamped_commands'] += nclamp
            V, cb, cc, sig = drive.outputs(v, tripped, oc, t0, dt, nsub)
            V = self._step_compiled(v, V, cb, cc, sig, cond, oc, t0, h, nsub, limit)
        else:
            v, nclamp = drive.sanitize(voltage)
            self.counters['clamped_commands'] += nclamp
            V, cb, cc, sig = drive.outputs(v, tripped, oc, t0, dt, nsub)
            for j in range(nsub):
                if pwm:
                    plant.substep(t0 + j * h, h, V[j], cb[j], None if cc is None else cc[j], sig, cond)
                else:
                    plant.substep(t0 + j * h, h, V, cb, cc, sig, cond)
                new = self._trip_check(limit, oc)
                if new is not None:
                    V, cb, cc, sig = drive.outputs(v, f.tripped, oc, t0, dt, nsub)
        self._applied = V.mean(axis=0) if pwm else V
        self.crank.step(dt)
        self.step_index += 1
        if self.gas_enabled:
            started = (plant.gas_t0 >= t0) & np.isfinite(plant.gas_t0)
            if started.any():
                self.gas.fired_cycle = np.where(started, cyc, self.gas.fired_cycle)
            if plant.gas_any and np.all((self.time - plant.gas_t0) * plant.inv_tau > 40.0):
                plant.gas_t0 = np.full(self.n_valves, -np.inf)
                plant.gas_any = False
        if plant.impacts:
            self._log_impacts()
        if self.backend != 'numba':      # (the compiled measure() does this itself)
            x = (plant.th - plant.th_seat) * (1.0 / (plant.th_stop - plant.th_seat))
            band = self.config['contact.bounce_band']
            self._armed_seat |= x > band
            self._armed_stop |= x < 1.0 - band
        self._measurement = self._measure()
        return self._measurement

    def _trip_check(self, limit, oc):
        """Over-current: trip (de-energise) every valve above the limit; returns the new mask or None."""
        absI = np.abs(self.plant.I)
        if absI.max() <= limit:
            return None
        f = self.faults
        new = (absI > limit) & ~f.tripped & ~oc
        if not new.any():
            return None
        self.counters['overcurrent_trips'] += int(np.count_nonzero(new))
        f.masks[FAULT_OVERCURRENT_TRIP] |= new
        self.drive.trip(new, self.plant.I)
        self._codes = f.codes()
        return new

    def _kernel_loop(self, arrays, sig, cond, cond_a, t0, h, nsub, limit, oc, retrip):
        """Run the compiled sub-steps; located events and over-current trips go back through
        Python.  ``retrip()`` gives new (V2, cb2, cc2, sig_a, sig) after a trip.  Returns V2."""
        run_substeps, STATUS_DONE, STATUS_EVENTS = self._krun, 0, 1
        plant, f = self.plant, self.faults
        V2, cb2, cc2, sig_a = arrays
        ev, q, w = self._kev, self._kq, self._kw
        j = 0
        while j < nsub:
            j, status = run_substeps(j, nsub, t0, h, plant.th, plant.om, plant.I, V2, cb2, cc2, sig_a, cond_a,
                                     plant.gas_t0, plant.free, plant.latched, plant.stuck, f.tripped, limit,
                                     self._kP, plant.th_seat, plant.th_stop, ev, plant.e_ohmic, plant.e_bus,
                                     plant.e_clamp)
            if status == STATUS_DONE:
                break
            if status == STATUS_EVENTS:
                t = t0 + j * h
                for i in np.flatnonzero(ev).tolist():
                    plant._resolve(i, t, h, plant.th, plant.om, plant.I, q, w, V2[j], sig, cond)
                    plant.e_ohmic[i] += plant.R * w[i]
                    plant.e_bus[i] += cb2[j, i] * q[i]
                    plant.e_clamp[i] += cc2[j, i] * q[i]
            if self._trip_check(limit, oc) is not None:     # STATUS_CHECK_TRIP, or after events
                V2, cb2, cc2, sig_a, sig = retrip()
            j += 1
        return V2

    def _step_compiled_zoh(self, voltage, oc, cond, t0, h, nsub, limit):
        """numba backend, averaged voltage: drive and sub-steps compiled, events/trips in Python."""
        drive_zoh = self._kdrive
        drive, f = self.drive, self.faults
        n = self.n_valves
        v = np.ascontiguousarray(voltage, dtype=np.float64)
        if v.shape != (n,):
            raise ValueError(f'voltage must have shape ({n},), got {v.shape}')
        if self._kV2 is None or self._kV2.shape[0] != nsub:
            self._kV2, self._kcb2, self._kcc2 = np.empty((nsub, n)), np.empty((nsub, n)), np.empty((nsub, n))
            self._ksig = np.empty(n)
            self._kdargs = None
        V2, cb2, cc2, sig_a = self._kV2, self._kcb2, self._kcc2, self._ksig
        dargs = self._kdargs
        if dargs is None or dargs[1] is not f.tripped or dargs[2] is not oc:
            dargs = self._kdargs = (drive.s, f.tripped, oc, drive.sign, drive.lo, drive.hi, drive.single,
                                    drive.unipolar, drive.vbus, drive.vclamp, drive.OVER_RANGE_TOL * drive.vbus,
                                    V2, cb2, cc2, sig_a)
        nclamp = drive_zoh(v, *dargs)
        if nclamp:
            self.counters['clamped_commands'] += nclamp
        cond_a = self._kones if cond is None else cond
        sig = sig_a if (drive.unipolar or f.tripped.any()) else None

        def retrip():   # an over-current trip changed the drive: recompute its outputs
            arrays = (np.empty((nsub, n)), np.empty((nsub, n)), np.empty((nsub, n)), np.empty(n))
            drive_zoh(v, *dargs[:11], *arrays)
            return (*arrays, arrays[3])

        V2 = self._kernel_loop((V2, cb2, cc2, sig_a), sig, cond, cond_a, t0, h, nsub, limit, oc, retrip)
        return V2[0].copy()

    def _step_compiled(self, v, V, cb, cc, sig, cond, oc, t0, h, nsub, limit):
        """The numba backend's sub-step loop; events and trips go back through Python."""
        drive, f = self.drive, self.faults
        n = self.n_valves

        def rows(a, fill):
            out = np.empty((nsub, n))
            out[:] = fill if a is None else a
            return out

        V2, cb2, cc2 = rows(V, 0.0), rows(cb, 0.0), rows(cc, 0.0)
        sig_a = self._kzeros if sig is None else np.ascontiguousarray(sig, dtype=float)
        cond_a = self._kones if cond is None else cond
        out = {'V': V}

        def retrip():   # an over-current trip changed the drive: recompute its outputs
            V, cb, cc, sig = drive.outputs(v, f.tripped, oc, t0, self.dt, nsub)
            out['V'] = V
            sig_a = self._kzeros if sig is None else np.ascontiguousarray(sig, dtype=float)
            return rows(V, 0.0), rows(cb, 0.0), rows(cc, 0.0), sig_a, sig

        self._kernel_loop((V2, cb2, cc2, sig_a), sig, cond, cond_a, t0, h, nsub, limit, oc, retrip)
        return out['V']

    def run(self, voltages) -> list:
        """Step through a (steps, n_valves) voltage array; returns the Measurements."""
        return [self.step(v) for v in np.asarray(voltages, dtype=float)]

    def _log_impacts(self):
        r = self.params.r
        names = self.layout.names
        k = self.step_index - 1
        # copy on write: earlier Measurements keep their own snapshot
        self.last_landing_velocity = self.last_landing_velocity.copy()
        self.landing_count = self.landing_count.copy()
        for (t, i, side, omc) in self.plant.impacts:
            vel = abs(r * omc)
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
        pl, se, p = self.plant, self.sensors, self.params
        if self.backend == 'numba' and self._kmeasure is not None:
            th, om, cur, lift, seated, at_stop = self._kmeasure(
                pl.th, pl.om, pl.I, pl.latched, se.q, p.r, pl.th_seat, pl.th_stop,
                self.config['contact.bounce_band'], se.measure_velocity, self._armed_seat, self._armed_stop)
            if se.sigma:
                cur = se.current(cur)
        else:
            th = se.theta(pl.th)
            om = se.omega(pl.om)
            cur = se.current(pl.I)
            lift = p.r * (th - p.theta_m_seat)
            seated = pl.latched == SEAT
            at_stop = pl.latched == STOP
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
