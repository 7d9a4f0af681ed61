"""Node processes: their environment, their command, start, log and stop (no rclpy).

Used by the tests, the benchmarks and the bringup supervisor alike.

- :func:`ros_env` — a child's environment: DDS confined to this machine (the
  loopback profile of ctamd_runtime.network.isolate), its ROS_DOMAIN_ID, Fast DDS,
  unbuffered Python output (so a log is complete when the node dies).
- :func:`executable_path` / :func:`node_command` — where ``ros2 run PKG EXE``
  finds a node (<prefix>/lib/<pkg>/<exe>, from the ament index).
- :class:`NodeProcess` — one node subprocess with its output in a log file,
  stopped by its own PID with SIGINT, then SIGTERM, then SIGKILL, each with a
  timeout (a SIGKILLed Fast DDS participant leaves shared-memory segments
  behind, so SIGKILL is the last resort).
"""
from __future__ import annotations

import importlib.util
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path


from ctamd_runtime.grace import GRACE_S

# SIGINT, then SIGTERM only this long after: run_node forces the exit on a signal after its grace
# period, so a node's clean-up (a bag being closed) gets the whole grace and 10 s more first.
SIGINT_WAIT_S = GRACE_S + 10.0


def ros_env(domain_id: int | None = None, extra: dict | None = None) -> dict:
    """This process's environment with the network rule enforced (and ``domain_id``, if given)."""
    from ctamd_runtime.network import isolate
    env = isolate(dict(os.environ))
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONUNBUFFERED'] = '1'
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env.update(extra or {})
    return env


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


def entry_module(package: str, executable: str) -> str | None:
    """The module of console script ``executable`` of ``package`` (``sim`` → ``ctamd_sim.sim_node``), or None."""
    from importlib.metadata import entry_points
    for ep in entry_points(group='console_scripts', name=executable):
        if ep.module.split('.')[0] == package:
            return ep.module
    return None


def find_executable(package: str, executable: str, module: str | None = None) -> Path | None:
    """:func:`executable_path`, or None when it is not installed or its module
    (default: its console script's) does not import (a declared-but-unwritten node)."""
    try:
        path = executable_path(package, executable)
        module = module or entry_module(package, executable)
        if module is None or importlib.util.find_spec(module) is None:
            return None
    except (FileNotFoundError, ImportError):
        return None
    return path


def node_command(package: str, executable: str, module: str | None = None) -> list[str]:
    """The installed executable if built, else ``python -m module`` (default: its console script's module)."""
    try:
        return [str(executable_path(package, executable))]
    except FileNotFoundError:
        module = module or entry_module(package, executable)
        if module is None:
            raise
    return [sys.executable, '-m', module]


class NodeProcess:
    """One node subprocess; use as a context manager or call start()/stop().

    ``log_path``: its stdout and stderr (None: discarded); ``append`` keeps
    what the file held.  ``own_group``: its own process group, so a terminal's
    Ctrl-C reaches only us and we choose the stop order.  ``echo`` receives the
    escalation notes of :meth:`stop` and the progress lines of :meth:`wait_for_log`.
    """

    def __init__(self, cmd: list[str], env: dict | None = None, log_path: str | Path | None = None,
                 ros_args: list[str] | None = None, *, name: str | None = None, append: bool = False,
                 own_group: bool = False, echo=None):
        self.cmd = [str(c) for c in cmd] + (['--ros-args', *ros_args] if ros_args else [])
        self.env = env if env is not None else ros_env()
        self.log_path = Path(log_path) if log_path else None
        self.name = name or Path(self.cmd[0]).name
        self.append = append
        self.own_group = own_group
        self.echo = echo or (lambda msg: None)
        self.proc: subprocess.Popen | None = None

    def start(self) -> 'NodeProcess':
        if self.log_path and 'ROS_LOG_DIR' not in self.env:     # rcl's log files: beside ours, not ~/.ros/log
            self.env = dict(self.env, ROS_LOG_DIR=str(self.log_path.parent / 'ros'))
        out = open(self.log_path, 'ab' if self.append else 'wb') if self.log_path else subprocess.DEVNULL
        try:
            self.proc = subprocess.Popen(self.cmd, env=self.env, stdout=out, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, process_group=0 if self.own_group else None)
        finally:
            if self.log_path:
                out.close()          # the child has its own copy
        return self

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    @property
    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.returncode

    def poll(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def wait(self, timeout: float | None = None) -> int:
        return self.proc.wait(timeout)

    def stop(self, sigint_timeout: float = SIGINT_WAIT_S, sigterm_timeout: float = 5.0,
             kill_timeout: float = 5.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL — each to this process's PID only; returns its exit code."""
        p = self.proc
        if p is None:
            return None
        for sig, timeout in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                             (signal.SIGKILL, kill_timeout)):
            if p.poll() is not None:
                break
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                if sig == signal.SIGKILL:
                    raise
                self.echo(f'{self.name} ignored {sig.name}; escalating')
        return p.returncode

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors='replace') if self.log_path else ''
        except OSError:
            return ''

    def tail(self, n: int = 8) -> str:
        """The last ``n`` log lines, indented."""
        return '\n'.join('    ' + line for line in self.log().splitlines()[-n:])

    def wait_for_log(self, pattern: str, timeout: float, progress: str | None = None, poll: float = 0.2,
                     echo=None) -> str:
        """Block until the log has a line matching ``pattern``; echo (default ``self.echo``) the
        lines matching ``progress``.

        For processes whose only start-up signal is a log line (the bringup
        supervisor's ``ready_log``); tests wait on ROS signals (ctamd_testing.ros).
        """
        if self.log_path is None:
            raise ValueError('wait_for_log needs a log file')
        echo = echo or self.echo
        want, show = re.compile(pattern), re.compile(progress) if progress else None
        seen, t_end = 0, time.monotonic() + timeout
        while True:
            lines = self.log().splitlines()
            for line in lines[seen:]:
                if show and show.search(line):
                    echo(f'[{self.name}] {line.split("] ", 1)[-1]}')
                if want.search(line):
                    return line
            seen = len(lines)
            if not self.alive():
                raise RuntimeError(f'{self.name} exited (code {self.returncode}) before logging /{pattern}/:\n'
                                   + self.tail())
            if time.monotonic() > t_end:
                raise TimeoutError(f'{self.name} did not log /{pattern}/ within {timeout:.0f} s')
            time.sleep(poll)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def final_counters(log: str, node: str) -> dict[str, int]:
    """The counters a node prints as it stops, '[node] final: k=v k=v ...' (its last such line).

    Only for what no topic can tell: the totals at the very end of a node's life.
    """
    line = [ln for ln in log.splitlines() if f'[{node}] final:' in ln][-1]
    pairs = (kv.split('=', 1) for kv in line.split('final:')[1].split() if '=' in kv)
    return {k: int(v) for k, v in pairs if v.isdigit()}
