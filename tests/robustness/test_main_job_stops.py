"""Issue 12 item 19: every way of stopping the main job stops all its nodes and closes the bag.

The `engine` executable (the main job) is started in its own process group,
as a terminal runs a foreground job; a terminal Ctrl-C is SIGINT to that
group (the nodes sit in groups of their own, so only the main job gets it).
Once the speed profile plays, the test sends the signals exactly, then checks
that the main job exits with 128 + the first signal, that no node it started
survives, that the bag has its metadata.yaml, and that no traceback was printed.

Before the fix: two Ctrl-C 0.3 s apart interrupted the supervisor's stop
(KeyboardInterrupt in the middle of it), and SIGTERM / SIGHUP killed the main
job at once (Python's default); 4-5 nodes kept running, the bag had no metadata.
"""
import os
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml

pytest.importorskip('rclpy')

from ctamd_bringup.suite import default_params_file  # noqa: E402
from ctamd_testing.domain import free_domain, release  # noqa: E402
from ctamd_testing.plans import planner_cache  # noqa: E402
from ctamd_testing.process import executable_path, ros_env  # noqa: E402

WATCHDOG_S = 60.0          # wall-clock watchdogs far above any stall of a loaded machine


@pytest.fixture
def ros_domain():
    d = free_domain()
    yield d
    release(d)


@pytest.fixture(scope='module')
def engine_yaml(tmp_path_factory):
    """The shipped YAML with one speed and a kept plan cache (start-up presolves 2 baseline plans)."""
    doc = yaml.safe_load(default_params_file().read_text())
    doc['planner']['ros__parameters'].update(speed_grid_rpm=[6000.0], cache_dir=str(planner_cache('robustness')),
                                             map={'enabled': False})   # baseline plans: no map to build
    doc['driver']['ros__parameters']['plans']['prefetch_rpm'] = [6000.0]
    doc['sim']['ros__parameters']['watchdog_timeout'] = WATCHDOG_S
    doc['driver']['ros__parameters'].setdefault('supervisor', {})['stale_timeout_s'] = WATCHDOG_S
    out = tmp_path_factory.mktemp('engine') / 'engine.yaml'
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


class MainJob:
    """The engine executable in its own process group, its output collected by a thread."""

    def __init__(self, out: Path, params: Path, domain: int):
        cmd = [str(executable_path('ctamd_bringup', 'engine')), '--profile', '6000:30.0', '--method', 'baseline',
               '--params', str(params), '--out', str(out)]
        self.p = subprocess.Popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, text=True, process_group=0)
        self.lines: list[str] = []
        self.reader = threading.Thread(target=lambda: self.lines.extend(self.p.stdout), daemon=True)
        self.reader.start()

    @property
    def text(self) -> str:
        return ''.join(self.lines)

    def node_pids(self) -> dict[str, int]:
        return {m.group(1): int(m.group(2)) for m in re.finditer(r'started (\w+) \(pid (\d+)\)', self.text)}

    def wait_for_log(self, log: Path, pattern: str, timeout: float = 400.0):
        t_end = time.monotonic() + timeout
        while not (log.exists() and re.search(pattern, log.read_text(errors='replace'))):
            assert self.p.poll() is None, f'main job exited early:\n{self.text}'
            assert time.monotonic() < t_end, f'no /{pattern}/ within {timeout:.0f} s:\n{self.text}'
            time.sleep(0.1)

    def send(self, sig):
        if sig == signal.SIGINT:
            os.killpg(self.p.pid, sig)      # a terminal Ctrl-C: the foreground group
        else:
            os.kill(self.p.pid, sig)

    def kill_leftovers(self, pids):
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def _running(pid: int) -> bool:
    try:
        status = Path(f'/proc/{pid}/status').read_text()
    except OSError:
        return False
    return 'zombie' not in status


@pytest.mark.parametrize('signals', [
    pytest.param([(signal.SIGINT, 0.0)], id='ctrl-c'),
    pytest.param([(signal.SIGINT, 0.0), (signal.SIGINT, 0.3)], id='ctrl-c-twice-0.3s'),
    pytest.param([(signal.SIGINT, 0.0), (signal.SIGINT, 0.0)], id='ctrl-c-twice-at-once'),
    pytest.param([(signal.SIGTERM, 0.0)], id='sigterm'),
    pytest.param([(signal.SIGHUP, 0.0)], id='sighup'),
    pytest.param([(signal.SIGTERM, 0.0), (signal.SIGINT, 0.3)], id='sigterm-then-ctrl-c'),
])
def test_every_way_of_stopping_the_main_job_stops_its_nodes_and_closes_the_bag(tmp_path, engine_yaml,
                                                                              ros_domain, signals):
    out = tmp_path / 'run'
    job = MainJob(out, engine_yaml, ros_domain)
    pids = {}
    try:
        # the speed profile has sent its first command at simulated t=0: the run is on
        job.wait_for_log(out / 'baseline' / 'logs' / 'speed_profile.log', r': t=0\.000 s')
        pids = job.node_pids()
        assert set(pids) >= {'recorder', 'planner', 'sim', 'driver', 'speed_profile'}, job.text
        for sig, delay in signals:
            time.sleep(delay)
            job.send(sig)
        rc = job.p.wait(timeout=300)
        job.reader.join(10.0)
        left = {name: pid for name, pid in pids.items() if _running(pid)}
        assert left == {}, f'nodes left running: {left}\n{job.text}'
        assert rc == 128 + signals[0][0], job.text
        assert 'Traceback' not in job.text, job.text
        assert (out / 'baseline' / 'bag' / 'metadata.yaml').exists(), job.text
    finally:
        if job.p.poll() is None:
            job.p.kill()
        job.kill_leftovers(pids.values())
