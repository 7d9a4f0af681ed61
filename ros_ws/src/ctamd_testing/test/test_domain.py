"""The free-domain picker: leases keep concurrent pickers apart, a bound port or a stale lease is handled."""
import os
import socket
import subprocess
import sys

import pytest

from ctamd_testing import domain


REAL_PORTS = domain._bound_udp_ports
PORTS = set()          # the ports the picker sees bound: other tests' DDS participants stay out of these tests


@pytest.fixture(autouse=True)
def own_leases(tmp_path, monkeypatch):
    monkeypatch.setattr(domain, 'LEASES', tmp_path / 'leases')
    monkeypatch.setattr(domain, '_bound_udp_ports', lambda: set(PORTS))
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    PORTS.clear()


def test_each_pick_is_a_different_leased_domain():
    picked = [domain.free_domain() for _ in range(20)]
    assert len(set(picked)) == 20 and all(1 <= d <= 101 for d in picked)
    for d in picked:
        assert (domain.LEASES / str(d)).read_text().split()[0] == str(os.getpid())
    domain.release(picked[0])
    assert not (domain.LEASES / str(picked[0])).exists()


def test_the_callers_own_domain_is_avoided(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '7')
    assert 7 not in {domain.free_domain() for _ in range(100)}


def test_a_bound_fast_dds_port_makes_a_domain_busy():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(('127.0.0.1', 7400 + 250 * 42 + 11))
        except OSError:
            pytest.skip('port in use')
        PORTS.update(REAL_PORTS())
        assert domain.domain_busy(42, PORTS)
    PORTS.intersection_update({7400 + 250 * 42 + 11})
    assert 42 not in {domain.free_domain() for _ in range(100)}


def test_a_dead_owners_lease_is_taken_over_a_live_one_is_not():
    child = subprocess.Popen([sys.executable, '-c', 'pass'])
    child.wait()
    domain.LEASES.mkdir(parents=True)
    for d in domain.DOMAINS:
        (domain.LEASES / str(d)).write_text(f'{child.pid} 1\n')          # all stale
    (domain.LEASES / '5').write_text(f'{os.getppid()} {domain._start_time(os.getppid())}\n')   # one live
    got = {domain.free_domain() for _ in range(100)}
    assert 5 not in got and len(got) == 100
    with pytest.raises(RuntimeError, match='no free ROS domain'):
        domain.free_domain()


def test_the_command_line_leases_to_the_given_owner():
    env = {**os.environ, 'TMPDIR': str(domain.LEASES.parent)}
    out = subprocess.run([sys.executable, '-m', 'ctamd_testing.domain', '--owner', str(os.getpid())],
                         env=env, capture_output=True, text=True, check=True).stdout
    d = int(out)
    assert (domain.LEASES.parent / 'ctamd_ros_domains' / str(d)).read_text().split()[0] == str(os.getpid())
