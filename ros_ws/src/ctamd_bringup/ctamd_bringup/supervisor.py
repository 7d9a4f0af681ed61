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
import re
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from .suite import NodeSpec


def executable_path(package: str, executable: str) -> Path:
    """Where ``ros2 run PACKAGE EXECUTABLE`` finds it: <prefix>/lib/<package>/<exe>."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        raise FileNotFoundError(f'package {package!r} is not installed (is install/setup.bash sourced?)') from None
    path = Path(prefix) / 'lib' / package / executable
    if not path.exists():
        raise FileNotFoundError(f'{path} does not exist: no executable {executable!r} in {package!r}')
    return path


def ros_environment(domain_id: int | None = None) -> dict:
    """This process's environment with the network rule enforced."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    return env


@dataclass
class Managed:
    spec: NodeSpec
    proc: subprocess.Popen
    log_path: Path | None
    reported: bool = False


class Supervisor:
    def __init__(self, nodes: list[NodeSpec], params_file: str | Path | None, *,
                 log_dir: str | Path | None = None, env: dict | None = None,
                 echo=print):
        self.nodes = list(nodes)
        self.params_file = params_file
        self.log_dir = Path(log_dir) if log_dir else None
        self.env = env if env is not None else ros_environment()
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
        m = self.procs[name]
        if m.log_path is None:
            raise ValueError('wait_for_log needs a log_dir')
        want, show = re.compile(pattern), re.compile(progress) if progress else None
        seen, t_end = 0, time.monotonic() + timeout
        while True:
            lines = m.log_path.read_text(errors='replace').splitlines() if m.log_path.exists() else []
            for line in lines[seen:]:
                if show and show.search(line):
                    self.echo(f'[{name}] {line.split("] ", 1)[-1]}')
                if want.search(line):
                    return line
            seen = len(lines)
            if m.proc.poll() is not None:
                raise RuntimeError(f'{name} exited (code {m.proc.returncode}) before logging /{pattern}/:\n'
                                   + _tail(m.log_path))
            if time.monotonic() > t_end:
                raise TimeoutError(f'{name} did not log /{pattern}/ within {timeout:.0f} s')
            time.sleep(poll)

    def start_node(self, spec: NodeSpec) -> Managed:
        cmd = [str(executable_path(spec.package, spec.executable)), *spec.ros_args(self.params_file)]
        log_path = self.log_dir / f'{spec.name}.log' if self.log_dir else None
        out = open(log_path, 'ab') if log_path else subprocess.DEVNULL
        try:
            proc = subprocess.Popen(cmd, env=self.env, stdout=out, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, process_group=0)
        finally:
            if log_path:
                out.close()
        self.procs[spec.name] = Managed(spec, proc, log_path)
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
                    tail = _tail(m.log_path)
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

    def stop_node(self, name: str, *, sigint_timeout: float = 10.0, sigterm_timeout: float = 5.0) -> int:
        """Stop one node: SIGINT, then SIGTERM, then SIGKILL; returns its exit code."""
        m = self.procs[name]
        for sig, wait in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout), (signal.SIGKILL, 5.0)):
            if m.proc.poll() is not None:
                break
            try:
                m.proc.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                m.proc.wait(wait)
            except subprocess.TimeoutExpired:
                if sig == signal.SIGKILL:
                    raise
                self.echo(f'[supervisor] {name} ignored {sig.name}; escalating')
        m.reported = True
        return m.proc.returncode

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


def _tail(path: Path | None, n: int = 8) -> str:
    if not path or not path.exists():
        return ''
    lines = path.read_text(errors='replace').splitlines()[-n:]
    return '\n'.join('    ' + line for line in lines)
