"""ComposedEngine: the driver's control law and the sim in one loop (no rclpy; composed_node.py wires it).

The ros2_control pattern: the controller (:class:`ctamd_driver.driver_core.DriverCore`) and the
hardware component (:class:`ctamd_sim.EngineSim`) share one loop, joined by an in-memory
actuator interface; topics carry only the slower interfaces.  Per step it computes exactly what
the lock-step pair computes over topics (ctamd_sim/lockstep.py, ctamd_driver/lockstep.py)::

    m = sim.measurement                       # state k (the sim publishes it, the driver reads it)
    v = driver.step(seen(m), engine)          # the answer to state k
    m = sim.step(v)                           # k -> k+1 with v held over the step

where ``seen(m)`` is the measurement as the driver gets it from ActuatorState (its time is the
header stamp k·dt_ns in whole nanoseconds, not k·dt) and ``engine`` the last engine/state the
sim published (every ``engine_state_every`` steps), both through the driver node's own
conversions.  Same cores, same inputs, so the same per-event metrics.

:meth:`ComposedEngine.advance` runs n steps and returns what is due for publishing (a
:class:`Slice`), decimated as the separate nodes decimate their topics.  Stretches of steps with
nothing to publish run in the compiled :class:`ctamd_bringup.composed_loop.ComposedLoop`
(the plain loop ``v = driver.step(m); m = sim.step(v)``, both halves compiled, Python per event
only), the driver then reading the crank from the measurement itself: at a held speed the same
as the last engine/state extrapolated, to rounding.  Plans come from the
planner through the node (ctamd_driver's PlanClient) into ``engine.driver`` between slices.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from types import SimpleNamespace

from ctamd_runtime.speed import MAX_SPEED_RPM, speed_command_error
from ctamd_sim import faults

NS = 1_000_000_000
HOLDS = ('uncovered', 'always', 'never')       # when time waits for the planner (waiting_for_plans)


@dataclass(frozen=True)
class Every:
    """Publishing decimations, in steps (0 = never); the separate nodes' parameters of the same meaning."""
    actuator: int = 1       # actuator/state and actuator/command: the in-memory interface, for the bag
    engine: int = 1         # engine/state (sim: engine_state_every); also what the driver sees of the crank
    joints: int = 10        # joint_states (sim: joint_states_every)
    controller: int = 20    # controller_state (driver: controller_state_decimation)
    clock: int = 20         # /clock


@dataclass(slots=True)
class StepOut:
    """What one step k has to publish, in the lock-step pair's order: engine/state, /clock,
    actuator/state (the sim's), then actuator/command, valve events, controller_state (the driver's)."""
    step: int
    measurement: object                 # ctamd_sim Measurement of step k
    voltage: object = None              # the command answering it (when actuator topics are due)
    engine: bool = False
    clock: bool = False
    actuator: bool = False
    joints: bool = False
    controller: dict | None = None      # DriverCore.controller_state() of step k
    events: list = field(default_factory=list)


@dataclass(slots=True)
class Slice:
    """The outputs of one advance(): the steps with something to publish, and the driver's log lines."""
    steps: list
    log: list


class ComposedEngine:
    """DriverCore and EngineSim in one loop; ``advance(n)`` steps both n times."""

    def __init__(self, driver, sim, every: Every = Every(), max_speed_rpm: float = MAX_SPEED_RPM,
                 compiled: bool = True):
        from ctamd_driver.convert import engine_input, measurement   # the driver node's own conversions
        from ctamd_driver.driver_core import EngineInput
        if list(driver.names) != list(sim.valve_names):
            raise ValueError(f'driver valves {driver.names} differ from the sim\'s {list(sim.valve_names)}')
        self.driver, self.sim, self.every = driver, sim, every
        self.max_speed_rpm = max_speed_rpm
        self.dt_ns = int(round(sim.dt * 1e9))
        if abs(self.dt_ns - sim.dt * 1e9) > 1e-6 * sim.dt * 1e9:
            raise ValueError(f'control_dt {sim.dt} s is not a whole number of nanoseconds')
        self._engine_input, self._measurement = engine_input, measurement
        self._no_engine = EngineInput(0.0, 0.0, 0, None)    # the driver node's NO_ENGINE (no engine state yet)
        self.engine = None                  # the last engine state the driver got (None: none yet)
        self.counters = dict(steps=0, clamped_voltages=0, rejected_engine_commands=0, events=0)
        self.loop = None
        if compiled:
            from .composed_loop import ComposedLoop
            self.loop = ComposedLoop(driver, sim)

    @property
    def step_index(self) -> int:
        return self.sim.step_index

    def seen(self, m):
        """Measurement ``m`` as the driver node hands it to DriverCore: through the driver's own
        conversion of an ActuatorState (ctamd_driver.convert.measurement), whose header stamp is
        the sim's k·dt_ns."""
        sec, ns = divmod(m.step * self.dt_ns, NS)
        msg = SimpleNamespace(step=m.step, header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=ns)),
                              theta_m=m.theta_m, current=m.current, voltage=m.voltage, seated=m.seated,
                              at_stop=m.at_stop, fault=m.fault, last_impact_velocity=m.last_impact_velocity,
                              impact_count=m.impact_count)
        return self._measurement(msg, self.driver.n)

    def advance(self, n: int, now: float | None = None) -> Slice:
        """Run n steps; ``now`` (wall clock) is the driver's heartbeat.  Returns what to publish.

        A stretch of steps with nothing to publish runs in the compiled loop (when there is one and
        it is usable), which returns after a step that finished a transition, so each event is
        published with its step; the other steps run one by one as the lock-step pair computes them.
        """
        sim, drv = self.sim, self.driver
        out = []
        before = sim.counters['clamped_commands']
        k, end = sim.step_index, sim.step_index + int(n)
        while k < end:
            quiet = self._quiet(k, end) if self.loop is not None else 0
            if quiet >= 2 and self.loop.usable():
                self.loop.advance(quiet, stop_on_events=True)
                if drv.events:                  # finished in the loop's last step
                    events = drv.pop_events()
                    out.append(StepOut(sim.step_index - 1, sim.measurement, events=events))
                    self.counters['events'] += len(events)
            else:
                self._step(out, now)
            k = sim.step_index
        self.counters['steps'] += int(n)
        self.counters['clamped_voltages'] += sim.counters['clamped_commands'] - before
        log = list(drv.log)
        drv.log.clear()
        drv.supervisor.log.clear()
        return Slice(out, log)

    def _quiet(self, k: int, end: int) -> int:
        """Steps from k on (before ``end``) at which nothing is due for publishing."""
        nxt = end
        for d in dataclasses.astuple(self.every):
            if d:
                nxt = min(nxt, -(-k // d) * d)
        return nxt - k

    def _step(self, out: list, now):
        """One step of the lock-step pair's computation, and what it has to publish."""
        sim, drv, ev = self.sim, self.driver, self.every
        m = sim.measurement
        k = m.step
        rec = None
        if ev.engine and k % ev.engine == 0:
            self.engine = self._engine_input(m) or self.engine    # NaN/negative: the last one kept
            rec = StepOut(k, m, engine=True)
        v = drv.step(self.seen(m), self.engine or self._no_engine, now=now)
        due_a = ev.actuator and k % ev.actuator == 0
        due_c = ev.clock and k % ev.clock == 0
        due_j = ev.joints and k % ev.joints == 0
        due_cs = ev.controller and k % ev.controller == 0 and drv.state
        events = drv.pop_events() if drv.events else None
        if due_a or due_c or due_j or due_cs or events or rec is not None:
            rec = rec or StepOut(k, m)
            rec.clock, rec.actuator, rec.joints = bool(due_c), bool(due_a), bool(due_j)
            if due_a:
                rec.voltage = v
            if due_cs:
                rec.controller = drv.controller_state()
            if events:
                rec.events = events
                self.counters['events'] += len(events)
            out.append(rec)
        sim.step(v)

    # -- the slower interfaces ------------------------------------------------------------
    def command_speed(self, rpm: float) -> str:
        """An engine/command: to the sim's crank and the driver, each with its own check (as the two
        nodes take it); '' or why the sim rejected it."""
        why = speed_command_error(rpm, self.max_speed_rpm)
        if why:
            self.counters['rejected_engine_commands'] += 1
        else:
            self.sim.set_speed_command(rpm)
        return why

    def set_fault(self, valve_name: str, code: int) -> tuple[bool, str]:
        """Inject (FAULT_NONE: clear) a fault on one valve ('' = every valve) of the sim: (success, message)."""
        return faults.inject(self.sim, valve_name, code)

    def waiting_for_plans(self, planner_available: bool, hold: str = 'uncovered') -> bool:
        """Whether time must wait for the planner (a loop many times faster than the lock-step pair,
        whose slow time gives the planner a head start, would run its events without plans):
        ``uncovered``, while a plan request is in flight and a valve kind has no covering plan for the
        engine speed (its openings would be skipped); ``always``, while any request is in flight (the
        plans a lock-step pair that never outruns the planner would have); ``never``."""
        drv = self.driver
        if hold not in HOLDS:
            raise ValueError(f'hold must be one of {HOLDS}, got {hold!r}')
        if hold == 'never' or not planner_available or not drv.policy.inflight:
            return False
        rpm = self.sim.engine_speed_rpm
        return hold == 'always' or not all(drv.store.can_open(k, rpm) for k in set(drv.kinds))

    # -- the sim's /diagnostics (ctamd_sim.convert.diagnostics reads these of its server) -------
    mode = 'composed'
    watchdog_tripped = False
    first_command = True

    @property
    def rejected_commands(self) -> int:
        return 0

    def summary(self) -> str:
        return f'step {self.step_index} ' + ' '.join(f'{k}={v}' for k, v in self.counters.items())
