"""A small process supervisor: what ``ros2 launch`` does for us, without launch.

Starts each node of the suite as its own process (the installed executable, as
``ros2 run`` would), each in its own process group so a terminal Ctrl-C
reaches the supervisor only and the stop order stays ours.  Stopping escalates
SIGINT → SIGTERM → SIGKILL with timeouts, per node, in the order given.
A node that dies while the run goes on is reported (and ends the run if it is
required).  No rclpy here: it supervises processes, not ROS entities.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ctamd_testing.process import SIGINT_WAIT_S, NodeProcess, executable_path, ros_env

from .suite import NodeSpec


@dataclass
class Managed:
    spec: NodeSpec
    proc: NodeProcess
    reported: bool = False


class Supervisor:
    def __init__(self, nodes: list[NodeSpec], params_file: str | Path | None, *,
                 log_dir: str | Path | None = None, env: dict | None = None,
                 echo=print):
        self.nodes = list(nodes)
        self.params_file = params_file
        self.log_dir = Path(log_dir) if log_dir else None
        self.env = env if env is not None else ros_env()
        self.echo = echo
        self.procs: dict[str, Managed] = {}

    def start(self, ready_timeout: float = 1800.0, progress: str | None = None):
        """Start the nodes in order; after a node with a ``ready_log`` wait for that line.

        ``progress``: a regex of that node's log lines to echo while waiting.
        """
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        for spec in self.nodes:
            self.start_node(spec)
            if spec.ready_log:
                self.wait_for_log(spec.name, spec.ready_log, ready_timeout, progress)

    def wait_for_log(self, name: str, pattern: str, timeout: float, progress: str | None = None, poll=0.2):
        """Block until node ``name`` logs a line matching ``pattern``; echo ``progress`` lines."""
        return self.procs[name].proc.wait_for_log(pattern, timeout, progress, poll, echo=self.echo)

    def start_node(self, spec: NodeSpec) -> Managed:
        cmd = [str(executable_path(spec.package, spec.executable)), *spec.ros_args(self.params_file)]
        log_path = self.log_dir / f'{spec.name}.log' if self.log_dir else None
        proc = NodeProcess(cmd, self.env, log_path, name=spec.name, append=True, own_group=True,
                           echo=lambda msg: self.echo(f'[supervisor] {msg}'))
        self.procs[spec.name] = Managed(spec, proc.start())
        self.echo(f'[supervisor] started {spec.name} (pid {proc.pid})')
        return self.procs[spec.name]

    def exited(self) -> dict[str, int]:
        """Nodes that have exited so far: name → return code (each reported once)."""
        gone = {}
        for name, m in self.procs.items():
            rc = m.proc.poll()
            if rc is not None:
                gone[name] = rc
                if not m.reported:
                    m.reported = True
                    tail = m.proc.tail()
                    self.echo(f'[supervisor] {name} exited with code {rc}' + (f'; last log lines:\n{tail}' if rc and tail else ''))
        return gone

    def wait(self, *, until_exit: str | None = None, timeout: float | None = None, poll: float = 0.2) -> str:
        """Block until ``until_exit`` exits (normal end), a required node dies, or the timeout.

        Returns 'done', 'failed:<name>' or 'timeout'.  Ctrl-C propagates as KeyboardInterrupt.
        """
        t_end = None if timeout is None else time.monotonic() + timeout
        while True:
            for name, rc in self.exited().items():
                if name == until_exit:
                    return 'done' if rc == 0 else f'failed:{name}'
                if self.procs[name].spec.required:
                    return f'failed:{name}'
            if t_end is not None and time.monotonic() > t_end:
                return 'timeout'
            time.sleep(poll)

    def stop_node(self, name: str, *, sigint_timeout: float = SIGINT_WAIT_S, sigterm_timeout: float = 5.0) -> int:
        """Stop one node: SIGINT, then SIGTERM, then SIGKILL; returns its exit code."""
        m = self.procs[name]
        rc = m.proc.stop(sigint_timeout, sigterm_timeout)
        m.reported = True
        return rc

    def stop(self, order: list[NodeSpec] | None = None, settle: float = 0.5) -> dict[str, int]:
        """Stop nodes in order, pausing ``settle`` s after each so what it sent last is delivered."""
        codes = {}
        for spec in order or list(reversed(self.nodes)):
            if spec.name in self.procs:
                running = self.procs[spec.name].proc.poll() is None
                codes[spec.name] = self.stop_node(spec.name)
                if running:
                    time.sleep(settle)
        return codes

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()



STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    """The main job was asked to stop: Ctrl-C, SIGTERM or SIGHUP (``signum``)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class StopSignals:
    """Ctrl-C, SIGTERM and SIGHUP all stop the main job the same way, whenever and however often sent.

    The first one raises :class:`Interrupted` where the job is (unless inside
    :meth:`shielded`, where it is only recorded); every later one is only noted,
    so nothing interrupts the supervisor while it stops the nodes and the
    recorder closes the bag.  Python's defaults would end the job at once on
    SIGTERM or SIGHUP, and a second Ctrl-C in the middle of the stop: both left
    nodes running (they sit in process groups of their own).
    """

    def __init__(self):
        self.first: int | None = None
        self._shielded = 0
        self._old: dict = {}

    @property
    def exit_code(self) -> int | None:
        """128 + the first signal, as a shell reports a job a signal ended."""
        return None if self.first is None else 128 + self.first

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def shielded(self):
        """A context in which a first signal is recorded but not raised (the stop itself)."""
        return _Shield(self)

    def _handle(self, signum, frame):
        name = signal.Signals(signum).name
        if self.first is None:
            self.first = signum
            if not self._shielded:
                raise Interrupted(signum)
            _note(f'[engine] {name}: stopping the suite once the current stop is done')
        else:
            # print() is not reentrant: a handler writes to the descriptor
            _note(f'[engine] {name} again: still stopping the nodes and closing the bag, please wait')


class _Shield:
    def __init__(self, signals: StopSignals):
        self.signals = signals

    def __enter__(self):
        self.signals._shielded += 1

    def __exit__(self, *exc):
        self.signals._shielded -= 1


def _note(msg: str):
    try:
        os.write(sys.stdout.fileno(), (msg + '\n').encode())
    except (OSError, ValueError):
        pass
