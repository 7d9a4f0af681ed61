"""The driver's side of the planner protocol (no rclpy).

Which plans to ask for and when is the core's ReplanPolicy (target speed,
deadband, one request in flight per kind/direction, timeout, backoff,
prefetch).  This client runs it against a planner that may be away:

- ``tick(now, ready)`` (a wall-clock timer): applies an engine-speed command
  that came before the valves were known, reports the planner coming and
  going, and returns the requests to send now (none while it is away: the
  driver keeps running on its cached plans, a plan for n rpm covering every
  speed <= n, closings taking the fastest plan kept);
- ``answered(request, answer, now)`` / ``failed(request, error, now)``: an
  accepted plan goes to the core's store; a failed call, an error code, a
  plan over ``max_samples`` (refused before it is built), one that does not
  validate or answers another kind/direction counts as an error and backs the
  request off (the policy retries it).  ``answered`` is ``accept(request,
  check(request, answer), now)``: ``check`` (size cap, validation,
  resampling) changes no state, so the node runs it off the control thread;
  ``accept`` (cheap: the store insert) runs on it;
- when the planner is back, the backed-off and outstanding requests go out
  again from the next tick (reconnect);
- a *provisional* answer (the planner's fallback or unpolished in-between
  plan, valid at its speed) is kept and used at once; the policy asks for its
  speed again with back-off until the exact plan arrives and replaces it for
  the next event (stats: ``plans_provisional`` answers, ``provisional_rerequests``,
  ``provisional_held`` plans kept now).

``logger`` is anything with info/warning/error(text, **kw) (an rclpy logger;
kw = throttle_duration_sec).
"""
from __future__ import annotations

from dataclasses import dataclass

from .parameters import default
from .plans import CHANNELS, Plan, PlanError


@dataclass(frozen=True)
class PlanRequest:
    valve_kind: str
    direction: str
    engine_speed_rpm: float
    method: str = ''                 # '' = the planner's default
    sample_rate_hz: float = 20000.0
    gas_force_peak: float = 0.0      # N (exhaust opening only; 0 = none)
    gas_force_decay: float = 0.0     # s


@dataclass(frozen=True)
class PlanAnswer:
    """The planner's response in core terms (convert.plan_answer builds it from the message)."""
    ok: bool                         # the planner reports success
    code: int | None = None          # its result code (None: no response at all)
    message: str = ''
    from_cache: bool = False
    plan: dict | None = None         # Plan.from_arrays keyword arguments (when ok)
    provisional: bool = False        # a fallback/unpolished plan: an exact one for this speed is being made


@dataclass(frozen=True)
class CheckedAnswer:
    """An answer after PlanClient.check: the plan ready for the store, or why it is not."""
    answer: PlanAnswer
    plan: Plan | None = None
    error: str = ''


class PlanClient:
    def __init__(self, logger, method: str = '', sample_rate_hz: float = 20000.0, gas_force_peak: float = 0.0,
                 gas_force_decay: float = 0.0, max_samples: int = default('plans.max_samples')):
        self.log = logger
        self.max_samples = int(max_samples)
        self.method, self.sample_rate_hz = str(method), float(sample_rate_hz)
        self.gas_force_peak, self.gas_force_decay = float(gas_force_peak), float(gas_force_decay)
        self.core = None
        self.planner_available: bool | None = None
        self.stats = dict(plan_requests=0, plans_accepted=0, plan_errors=0, plans_provisional=0,
                          provisional_rerequests=0, provisional_held=0)
        self._pending_speed = None

    def attach(self, core):
        """The DriverCore whose plans this client fetches (once the valves are known)."""
        self.core = core

    def command_speed(self, rpm) -> bool:
        """An engine-speed command: to the core, or kept for the first tick after attach (True)."""
        if self.core is None:
            self._pending_speed = rpm
            return True
        return self.core.set_speed_command(rpm)

    def tick(self, now: float, ready: bool) -> list[PlanRequest]:
        core = self.core
        if core is None:
            return []
        if self._pending_speed is not None:
            core.set_speed_command(self._pending_speed)
            self._pending_speed = None
        if ready != self.planner_available:
            self.log.info('planner available' if ready else 'planner not available: keeping cached plans')
            self.planner_available = ready
        out = []
        for kind, direction, rpm in core.plan_requests(now, ready):
            gas = kind == 'exhaust' and direction == 'open' and self.gas_force_peak > 0
            out.append(PlanRequest(kind, direction, float(rpm), self.method, self.sample_rate_hz,
                                   self.gas_force_peak if gas else 0.0, self.gas_force_decay if gas else 0.0))
            self.stats['plan_requests'] += 1
        self.stats['provisional_rerequests'] = core.policy.provisional_rerequests
        return out

    def failed(self, req: PlanRequest, error: BaseException, now: float):
        """The call itself failed (no answer)."""
        self._error(req, now)
        self.log.error(f'plan request {req.valve_kind}/{req.direction} @ {req.engine_speed_rpm:g} rpm failed: {error}')

    def answered(self, req: PlanRequest, answer: PlanAnswer, now: float) -> Plan | None:
        """The planner's answer to ``req``: the accepted plan, or None (counted, logged, backed off)."""
        return self.accept(req, self.check(req, answer), now)

    def check(self, req: PlanRequest, answer: PlanAnswer) -> CheckedAnswer:
        """Size cap, then build, validate and tabulate the answer's plan; changes no state (any thread)."""
        if not answer.ok or self.core is None:
            return CheckedAnswer(answer)
        try:
            n = max(len(answer.plan[c]) for c in ('time',) + CHANNELS)
            if n > self.max_samples:
                raise PlanError(f'{n} samples exceed plans.max_samples = {self.max_samples}')
            plan = Plan.from_arrays(**answer.plan, provisional=bool(answer.provisional))
            if plan.key != (req.valve_kind, req.direction):
                raise PlanError(f'asked for {req.valve_kind}/{req.direction}, got {plan.valve_kind}/{plan.direction}')
            return CheckedAnswer(answer, self.core.store.prepare(plan))
        except (PlanError, ValueError) as e:
            return CheckedAnswer(answer, error=str(e))

    def accept(self, req: PlanRequest, checked: CheckedAnswer, now: float) -> Plan | None:
        """A checked answer: into the store (cheap; the control thread), or counted, logged, backed off."""
        what = f'{req.valve_kind}/{req.direction} @ {req.engine_speed_rpm:g} rpm'
        answer = checked.answer
        if not answer.ok:
            self._error(req, now)
            self.log.error(f'planner answered {what} with code {answer.code}: {answer.message}',
                           throttle_duration_sec=5.0)
            return None
        if checked.error:
            self.core.reject_plan(req.valve_kind, req.direction, req.engine_speed_rpm, checked.error,
                                  counted_by_store=False)
            self._error(req, now)
            self.log.error(f'plan {what} rejected: {checked.error}')
            return None
        plan = self.core.add_plan(checked.plan, prepared=True)
        self.core.policy.answered(req.valve_kind, req.direction, req.engine_speed_rpm, True, now, plan.provisional)
        self.stats['plans_accepted'] += 1
        self.stats['plans_provisional'] += int(plan.provisional)
        self.stats['provisional_held'] = self.core.store.provisional_count()
        line = (f'plan {req.valve_kind}/{req.direction} @ {plan.engine_speed_rpm:g} rpm accepted: 5-95 '
                f'{plan.t_5_95 * 1e3:.3f} ms, loss {plan.ohmic_loss:.3f} J{" (cached)" if answer.from_cache else ""}')
        if plan.provisional:        # asked again with back-off until the exact one comes: one line per 5 s
            self.log.info(f'{line}, provisional (asking again for the exact plan)', throttle_duration_sec=5.0)
        else:
            self.log.info(line)
        return plan

    def _error(self, req: PlanRequest, now: float):
        self.stats['plan_errors'] += 1
        self.core.policy.answered(req.valve_kind, req.direction, req.engine_speed_rpm, False, now)
