"""``run_node``: the one main loop of every CTAMD node.

Why not ``rclpy.spin`` in ``try/except KeyboardInterrupt``: rclpy's own signal
handler raises KeyboardInterrupt wherever the main thread happens to be and
shuts the context down from another thread.  A Ctrl-C could then land in a
callback that is publishing, in ``destroy_node``, or before the context reads
as shut down, and the process exited 1 with a traceback instead of 0 (rarely,
on a loaded CI machine).  Here SIGINT and SIGTERM only set a flag: the
executor spins in short slices and stops between callbacks, then the node is
cleaned up and the context shut down, in that order.

Later signals: a ``ros2 launch`` Ctrl-C is a SIGINT to every process of the
group, then launch's own SIGINT 0–500 ms later, SIGTERM after 5 s and SIGKILL
later.  Those follow-ups must not cut the clean-up short (a node exited -2
and the recorder's bag lost its metadata.yaml), so a signal within
:data:`GRACE_S` of the first is only noted; a later one forces the exit (code
130) — but never inside a :func:`critical` section such as closing a bag: it
waits for the section's end.  Once a signal-stopped ``run_node`` has cleaned
up, SIGINT and SIGTERM are ignored, so a follow-up landing in the
interpreter's teardown (DDS destructors) cannot turn exit 0 into -2 or -15.

Hot subscriptions (``run_node(..., hot=...)``): the lock-step topics arrive
at the step rate, and one pass of rclpy's executor costs more Python than the
message's own work (it rebuilds its wait set from every subscription, timer,
service and event of the node on each ``spin_once``).  A :class:`HotLane`
waits on a wait set of those subscriptions only and takes and handles their
messages directly, in the order given (``engine/state`` before
``actuator/state``: a step's pair is handled in publication order); the
executor gets its turn every :data:`EXECUTOR_TURN_S` of wall time for the
timers, services and the other subscriptions (one wait-set build per turn,
not per message), and after a turn with no hot message it waits itself.  The hot subscriptions stay in the
executor too, so a message the lane has not taken yet is handled either way.

Exit codes: 0 after a signal or when the node says it is finished, 2 for a
configuration error (a one-line message, no traceback), 1 for a real crash
while the node is built or cleaned up (the traceback is printed).

A callback's exception never ends the node: one hostile request (a
``set_parameters`` with ParameterValue type 255 makes rclpy's own parameter
service raise ValueError) must not stop a suite.  It is printed (the traceback
the first time per kind, later ones as one line, thinning out), counted in
:data:`callback_errors` (nodes put ``callback_errors.count`` in /diagnostics)
and the executor goes on.

Parameters: ``declare_schema(node, SCHEMA)`` declares one ROS parameter per
entry of a :class:`ctamd_runtime.schema.Schema` (descriptor with type,
description and unit, range, choices, read-only unless ``live``), reads them
and returns the validated flat config; a bad value raises ConfigError, which
``run_node`` turns into exit 2 with one line.  ``watch_schema(node, SCHEMA,
apply)`` then validates every ``ros2 param set`` against the schema and hands
the live ones to ``apply(name, value)``.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from typing import Callable

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import (ConditionReachedException, Executor, ExternalShutdownException, ShutdownException,
                             SingleThreadedExecutor, TimeoutException)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from .grace import GRACE_S
from .network import require_isolation
from .schema import ConfigError, Param, Schema

# engine/command, for its publisher (speed_profile) and its subscribers (sim, driver) alike: reliable and
# latched, so a node that starts late still gets the speed (a volatile subscriber would not)
ENGINE_COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
# actuator/state, actuator/command, engine/state, controller_state and /clock, for the sim and the driver
# alike: reliable and volatile (a late joiner must not get stale steps).  Lock-step needs one message in
# flight, but a recorder may lag: a reliable writer drops what its history no longer holds, so keep 2000
# steps (0.1 s simulated, seconds of wall time) for a slow reader to catch up.
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
SLICE_S = 0.1          # longest a signal waits for the executor's wait to return
EXECUTOR_TURN_S = 0.05  # the executor's timers, services and other subscriptions run at least this often
EXECUTOR_TURN_CALLBACKS = 16    # callbacks the executor may run per turn (the rest in the next turn)
CONFIG_ERROR = 2
_INT64 = (-2 ** 63, 2 ** 63 - 1)
_ROS_TYPE = {'bool': Parameter.Type.BOOL, 'int': Parameter.Type.INTEGER, 'float': Parameter.Type.DOUBLE,
             'str': Parameter.Type.STRING,
             'int[]': Parameter.Type.INTEGER_ARRAY, 'float[]': Parameter.Type.DOUBLE_ARRAY,
             'str[]': Parameter.Type.STRING_ARRAY}


def descriptor(p: Param) -> ParameterDescriptor:
    """The ParameterDescriptor ``ros2 param describe`` shows for ``p``."""
    d = ParameterDescriptor(name=p.name, type=_ROS_TYPE[p.type_name].value, description=p.text,
                            read_only=not p.live)
    if p.choices:
        d.additional_constraints = 'one of: ' + ', '.join(str(c) for c in p.choices)
    elif p.is_list and p.rule:
        d.additional_constraints = f'each element {p.rule}'
    if not p.is_list and p.scalar_type is float and (p.lo is not None or p.hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(p.lo) if p.lo is not None else -float('inf'),
            to_value=float(p.hi) if p.hi is not None else float('inf'), step=0.0)]
    if not p.is_list and p.scalar_type is int and (p.lo is not None or p.hi is not None):
        d.integer_range = [IntegerRange(from_value=int(p.lo) if p.lo is not None else _INT64[0],
                                        to_value=int(p.hi) if p.hi is not None else _INT64[1], step=1)]
    return d


def _ros_value(v):
    """A parameter value as the schema takes it (arrays as lists)."""
    return v if v is None or isinstance(v, (bool, int, float, str)) else list(v)


def _read(node, name: str):
    try:
        return _ros_value(node.get_parameter(name).value)
    except ParameterUninitializedException:
        return None     # an optional parameter nobody set


def declare_schema(node, schema: Schema) -> dict:
    """Declare every parameter of ``schema`` on ``node``, read them, return the validated flat config.

    Parameters the node already has (``use_sim_time``, which rclpy declares)
    get the schema's descriptor, and its default unless a value was given.  A value of the wrong type or out of range, or
    a failed cross-field check, raises :class:`ConfigError` naming the key.
    """
    for p in schema:
        d = descriptor(p)
        try:
            if node.has_parameter(p.name):
                # rclpy declared it with its own default (use_sim_time: false); the schema's
                # default wins unless the command line or a params file gave a value.
                if p.name not in node._parameter_overrides and _read(node, p.name) != p.default:
                    node.set_parameters([Parameter(p.name, value=p.fresh_default())])
                node.set_descriptor(p.name, d)
            else:
                node.declare_parameter(p.name, _ROS_TYPE[p.type_name] if p.optional else p.fresh_default(), d)
        except ParameterException as e:
            hint = ' (write a float with a decimal point, e.g. 20000.0)' if p.scalar_type is float else ''
            raise ConfigError(f'{schema.name} config {p.name}: {e}{hint}') from None
    return schema.resolve({p.name: _read(node, p.name) for p in schema})


def watch_schema(node, schema: Schema, apply: Callable[[str, object], None]):
    """Validate every parameter change against ``schema``; hand the live ones to ``apply(name, value)``.

    Call it after :func:`declare_schema` (rclpy runs these callbacks for
    declarations too).  A read-only parameter, a bad value or a failed
    cross-field check fails the ``set_parameters`` request with the reason; an
    exception from ``apply`` fails it too (ValueError, as its message).
    Parameters outside the schema are left to the node's other callbacks.
    Returns the callback handle (for ``node.remove_on_set_parameters_callback``).
    """
    def on_set(params) -> SetParametersResult:
        mine = [p for p in params if p.name in schema]
        try:
            for p in mine:
                if not schema[p.name].live:
                    raise ConfigError(f'{p.name} is read-only: it is read once at start-up (restart the node '
                                      'with the new value)')
            changes = {p.name: _ros_value(p.value) for p in mine}
            base = {q.name: _read(node, q.name) for q in schema}
            cfg = schema.resolve(changes, base=base)
            for name in changes:
                apply(name, cfg[name])
        except (ConfigError, ValueError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    return node.add_on_set_parameters_callback(on_set)


class CallbackErrors:
    """The exceptions callbacks raised: counted, printed without flooding, never fatal."""

    def __init__(self):
        self.count = 0
        self.last = ''          # 'Type: message' of the latest one
        self._kinds: set = set()

    def record(self, name: str, exc: BaseException):
        self.count += 1
        self.last = f'{type(exc).__name__}: {exc}'
        tb = traceback.extract_tb(exc.__traceback__)
        kind = (type(exc), tb[-1].filename, tb[-1].lineno) if tb else (type(exc),)
        first = kind not in self._kinds
        self._kinds.add(kind)
        if first or self.count & (self.count - 1) == 0:     # new kinds, then at counts 2, 4, 8, ...
            text = ''.join(traceback.format_exception(exc)) if first else self.last + '\n'
            print(f'[{name}] a callback raised; the node goes on (callback errors: {self.count}):\n{text}',
                  end='', file=sys.stderr, flush=True)


callback_errors = CallbackErrors()
"""This process's callback exceptions (one node per process): ``count`` and ``last``."""


FORCED_EXIT = 130


def _say(text: str):
    os.write(2, text.encode() + b'\n')      # not print(): a handler may interrupt a print (reentrant I/O)


class StopFlag:
    """Set by the first SIGINT/SIGTERM; later ones force the exit only after ``grace_s``."""

    def __init__(self, name: str, grace_s: float = GRACE_S):
        self.name, self.grace_s = name, grace_s
        self.event = threading.Event()
        self.first: float | None = None      # monotonic time of the first signal
        self.critical: list[str] = []        # what is being done that a forced exit must not cut
        self.force_pending = False

    def __call__(self, signum, _frame):
        sig = signal.Signals(signum).name
        if self.first is None:
            self.first = time.monotonic()
            self.event.set()
            return
        waited = time.monotonic() - self.first
        if waited < self.grace_s:
            _say(f'[{self.name}] {sig}: already stopping ({waited:.1f} s; a signal after {self.grace_s:g} s '
                 'forces the exit)')
        elif self.critical:
            self.force_pending = True
            _say(f'[{self.name}] {sig}: forced exit once {self.critical[-1]} is done')
        else:
            self.force(sig)

    def force(self, why: str):
        _say(f'[{self.name}] {why}: forced exit')
        os._exit(FORCED_EXIT)

    def is_set(self) -> bool:
        return self.event.is_set()


_stop: StopFlag | None = None        # the running run_node's flag


@contextmanager
def critical(what: str):
    """A section a forced exit must not cut (e.g. ``with critical('closing the bag'):``)."""
    stop = _stop
    if stop is None:
        yield
        return
    stop.critical.append(what)
    try:
        yield
    finally:
        stop.critical.pop()
        if stop.force_pending and not stop.critical:
            stop.force(f'{what} done')


def _cleanup(steps):
    """Run each zero-argument callable of ``steps``; re-raise the first exception at the end."""
    first = None
    for step in steps:
        try:
            step()
        except BaseException as e:     # noqa: BLE001 - the later steps must still run
            if first is not None:
                traceback.print_exception(e)
            first = first or e
    if first is not None:
        raise first


class HotLane:
    """Hot subscriptions taken and handled without the executor (see the module's docstring)."""

    def __init__(self, node, subscriptions):
        subs = list(subscriptions)
        if not subs:
            raise ValueError('a HotLane needs at least one subscription')
        self._subs = [(s.handle, s.msg_type, s.raw, s.callback) for s in subs]
        self._handles = [s.handle for s in subs]
        self._wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, 0, 0, node.context.handle)

    def take(self) -> int:
        """Handle every message waiting, one per subscription per pass in their order; returns how many."""
        n, again = 0, True
        while again:
            again = False
            for handle, msg_type, raw, callback in self._subs:
                got = handle.take_message(msg_type, raw)
                if got is not None:
                    n += 1
                    again = True
                    callback(got[0])
        return n

    def wait(self, timeout_s: float):
        """Wait up to ``timeout_s`` for a message on any hot subscription (then :meth:`take` them)."""
        ws = self._wait_set
        ws.clear_entities()
        for h in self._handles:
            ws.add_subscription(h)
        ws.wait(int(timeout_s * 1e9))        # releases the GIL: worker threads run meanwhile


def executor_turn(executor: Executor, max_callbacks: int = EXECUTOR_TURN_CALLBACKS):
    """Run what is ready in ``executor`` now (at most ``max_callbacks`` callbacks), without waiting."""
    for _ in range(max_callbacks):
        try:
            handler, _entity, _node = executor.wait_for_ready_callbacks(timeout_sec=0)
        except (TimeoutException, ShutdownException, ConditionReachedException):
            return
        handler()
        if handler.exception() is not None:
            raise handler.exception()


def _spin_hot(executor: Executor, lane: HotLane, stop: 'StopFlag'):
    """One round: hot messages for EXECUTOR_TURN_S, then the executor's turn (a blocking wait if none came)."""
    t_end = time.monotonic() + EXECUTOR_TURN_S
    flowing = False
    while not stop.is_set():
        if lane.take():
            flowing = True
        remaining = t_end - time.monotonic()
        if remaining <= 0:
            break
        lane.wait(remaining)
    if flowing:
        executor_turn(executor)
    else:                   # quiet for a whole round: wait in the executor (a hot message wakes it too)
        executor.spin_once(timeout_sec=SLICE_S)
        executor_turn(executor)         # and the rest of what is ready


def run_node(make_node: Callable[[], object], *, name: str, args=None,
             make_executor: Callable[[object], Executor] | None = None,
             hot: Callable[[object], list] | None = None,
             config_errors: tuple[type[BaseException], ...] = (),
             finished: Callable[[object], bool] | None = None,
             on_stop: Callable[[object], None] | None = None,
             on_exit: Callable[[object], None] | None = None) -> int:
    """Build the node, spin it until a signal (or ``finished(node)``), clean up; return the exit code.

    ``make_executor(node)`` gives the executor (default single-threaded);
    ``hot(node)`` the subscriptions of a :class:`HotLane` (taken in that order; none: the executor alone);
    ``config_errors`` are the exception types that mean a bad configuration
    while the node is built; ``on_stop(node)`` runs before the executor shuts
    down (cancel background work), ``on_exit(node)`` after it, before the node
    is destroyed (wait for workers, flush, print final counters).
    """
    global _stop
    config_errors = tuple(config_errors) + (ConfigError, ParameterException, ParameterUninitializedException)
    require_isolation(name)           # exits 2 (one line) before DDS starts if it could leave this machine
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = _stop = StopFlag(name)
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    node = executor = None
    try:
        try:
            node = make_node()
        except config_errors as e:
            print(f'[{name}] configuration error: {e}', file=sys.stderr, flush=True)
            return CONFIG_ERROR
        executor = make_executor(node) if make_executor else SingleThreadedExecutor()
        executor.add_node(node)
        hot_subs = hot(node) if hot is not None else ()
        lane = HotLane(node, hot_subs) if hot_subs else None
        while not stop.is_set() and rclpy.ok() and not (finished and finished(node)):
            try:
                if lane is None:
                    executor.spin_once(timeout_sec=SLICE_S)
                else:
                    _spin_hot(executor, lane, stop)
            except ExternalShutdownException:
                raise
            except Exception as e:      # a callback's exception: the node goes on
                callback_errors.record(name, e)
    except ExternalShutdownException:
        pass                      # someone shut the context down: a requested stop
    finally:
        try:
            # every clean-up step runs even if an earlier one raised; the first error is re-raised after
            steps = []
            if node is not None and on_stop is not None:
                steps.append(lambda: on_stop(node))
            if executor is not None:
                steps.append(lambda: executor.shutdown(timeout_sec=2.0))
            if node is not None and on_exit is not None:
                steps.append(lambda: on_exit(node))
            if node is not None:
                steps.append(node.destroy_node)
            _cleanup(steps)
        finally:
            rclpy.try_shutdown()
            _stop = None
            for s, h in previous.items():
                # Stopped by a signal, the process is exiting: ignore the follow-ups in the
                # interpreter's teardown (it resets Python handlers to the default, not SIG_IGN).
                signal.signal(s, signal.SIG_IGN if stop.first is not None else h)
    return 0
