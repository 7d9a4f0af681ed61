"""``run_node``: the one main loop of every CTAMD node.

Why not ``rclpy.spin`` in ``try/except KeyboardInterrupt``: rclpy's own signal
handler raises KeyboardInterrupt wherever the main thread happens to be and
shuts the context down from another thread.  A Ctrl-C could then land in a
callback that is publishing, in ``destroy_node``, or before the context reads
as shut down, and the process exited 1 with a traceback instead of 0 (rarely,
on a loaded CI machine).  Here SIGINT and SIGTERM only set a flag: the
executor spins in short slices and stops between callbacks, then the node is
cleaned up and the context shut down, in that order.  A second signal while
cleaning up forces the exit (KeyboardInterrupt, code 130).

Exit codes: 0 after a signal or when the node says it is finished, 2 for a
configuration error (a one-line message, no traceback), 1 for a real crash
(the traceback is printed).
"""
from __future__ import annotations

import signal
import sys
import threading
from typing import Callable

import rclpy
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

SLICE_S = 0.1          # longest a signal waits for the executor's wait to return
CONFIG_ERROR = 2


class StopFlag:
    """Set by SIGINT/SIGTERM (or by the node); a second signal raises KeyboardInterrupt."""

    def __init__(self):
        self.event = threading.Event()

    def __call__(self, signum, _frame):
        if self.event.is_set():
            raise KeyboardInterrupt
        self.event.set()

    def is_set(self) -> bool:
        return self.event.is_set()


def run_node(make_node: Callable[[], object], *, name: str, args=None,
             make_executor: Callable[[object], Executor] | None = None,
             config_errors: tuple[type[BaseException], ...] = (),
             finished: Callable[[object], bool] | None = None,
             on_stop: Callable[[object], None] | None = None,
             on_exit: Callable[[object], None] | None = None) -> int:
    """Build the node, spin it until a signal (or ``finished(node)``), clean up; return the exit code.

    ``make_executor(node)`` gives the executor (default single-threaded);
    ``config_errors`` are the exception types that mean a bad configuration
    while the node is built; ``on_stop(node)`` runs before the executor shuts
    down (cancel background work), ``on_exit(node)`` after it, before the node
    is destroyed (wait for workers, flush, print final counters).
    """
    config_errors = tuple(config_errors) + (ParameterException, ParameterUninitializedException)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopFlag()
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
        while not stop.is_set() and rclpy.ok() and not (finished and finished(node)):
            executor.spin_once(timeout_sec=SLICE_S)
    except ExternalShutdownException:
        pass                      # someone shut the context down: a requested stop
    except KeyboardInterrupt:
        pass                      # a second signal while a callback ran
    finally:
        try:
            if node is not None and on_stop is not None:
                on_stop(node)
            if executor is not None:
                executor.shutdown(timeout_sec=2.0)
            if node is not None:
                if on_exit is not None:
                    on_exit(node)
                node.destroy_node()
        finally:
            rclpy.try_shutdown()
            for s, h in previous.items():
                signal.signal(s, h)
    return 0
