"""The supervisor on stand-in node processes: start order, ready lines, the lines it echoes, stop escalation."""
import signal
import sys
import textwrap

import pytest

from ctamd_bringup import supervisor
from ctamd_bringup.suite import NodeSpec

NODES = {
    # logs a progress line, then its ready line; SIGINT ends it cleanly
    'slow': '''
        import signal, sys, time
        signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
        time.sleep(0.3)
        print('[slow] presolve 1/2', flush=True)
        print('[slow] presolve done', flush=True)
        time.sleep(60)
    ''',
    # ignores SIGINT: the supervisor escalates to SIGTERM
    'stubborn': '''
        import signal, time
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        print('[stubborn] up', flush=True)
        time.sleep(60)
    ''',
    'crash': '''
        print('[crash] about to fail', flush=True)
        raise SystemExit(3)
    ''',
}


@pytest.fixture
def fake_nodes(tmp_path, monkeypatch):
    for name, code in NODES.items():
        exe = tmp_path / name
        exe.write_text(f'#!{sys.executable}\n' + textwrap.dedent(code))
        exe.chmod(0o755)
    monkeypatch.setattr(supervisor, 'executable_path', lambda package, executable: tmp_path / executable)
    return tmp_path


def spec(name, **kw):
    return NodeSpec(name, 'pkg', name, **kw)


def test_start_waits_for_ready_lines_and_stop_escalates(fake_nodes):
    said = []
    sup = supervisor.Supervisor([spec('slow', ready_log='presolve done'), spec('stubborn')], None,
                                log_dir=fake_nodes / 'logs', echo=said.append)
    sup.start(ready_timeout=30.0, progress='presolve')
    try:
        pids = {n: m.proc.pid for n, m in sup.procs.items()}
        assert said[:4] == [f'[supervisor] started slow (pid {pids["slow"]})', '[slow] presolve 1/2',
                            '[slow] presolve done', f'[supervisor] started stubborn (pid {pids["stubborn"]})']
        assert sup.wait(timeout=0.5) == 'timeout'
    finally:
        rc = sup.stop_node('stubborn', sigint_timeout=0.5)
        codes = sup.stop(settle=0.0)
    assert rc == -signal.SIGTERM and codes == {'stubborn': -signal.SIGTERM, 'slow': 0}
    assert '[supervisor] stubborn ignored SIGINT; escalating' in said
    assert (fake_nodes / 'logs' / 'stubborn.log').read_text() == '[stubborn] up\n'


def test_a_required_node_that_dies_ends_the_run_with_its_log_tail(fake_nodes):
    said = []
    sup = supervisor.Supervisor([spec('slow'), spec('crash')], None, log_dir=fake_nodes / 'logs', echo=said.append)
    sup.start()
    try:
        assert sup.wait(timeout=30.0) == 'failed:crash'
    finally:
        sup.stop(settle=0.0)
    assert '[supervisor] crash exited with code 3; last log lines:\n    [crash] about to fail' in said


def test_a_node_that_exits_before_its_ready_line_fails_the_start(fake_nodes):
    sup = supervisor.Supervisor([spec('crash', ready_log='never')], None, log_dir=fake_nodes / 'logs',
                                echo=lambda m: None)
    with pytest.raises(RuntimeError, match=r'crash exited \(code 3\) before logging /never/'):
        sup.start(ready_timeout=30.0)
