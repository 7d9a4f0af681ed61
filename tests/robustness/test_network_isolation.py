"""Issue 12 item 21: the suite is not reachable from the network.

(a) ``ss -lunp``: with a sim (free_run) and a planner (presolve:=false)
    running in the environment ctamd_testing.process.ros_env gives them, none of
    their UDP sockets is bound outside 127.0.0.0/8.
(b) a participant in a network namespace the test creates (a veth pair with
    10.203.x.y/30 on both ends) sees none of the suite's topics and gets no data,
    while a participant on localhost does.
(c) the guard: a node started without the loopback profile exits 2 with one line.
"""
from __future__ import annotations

import ipaddress
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ctamd_testing.process import NodeProcess, node_command, ros_env

pytest.importorskip('rclpy')
pytest.importorskip('ctamd_interfaces.msg')

from ctamd_interfaces.msg import EngineState  # noqa: E402
from ctamd_sim.sim_node import LOCKSTEP_QOS  # noqa: E402
from ctamd_testing.ros import RosHarness  # noqa: E402

STARTUP_TIMEOUT = 90.0
PROBE_WAIT_S = 10.0        # the namespace probe listens this long after it saw its control talker
SUITE_TOPICS = ('/engine/state', '/actuator/state', '/joint_states', '/diagnostics', '/plans')
SIM_ARGS = ['-p', 'mode:=free_run', '-p', 'free_run_tick:=0.02', '-p', 'free_run_real_time_factor:=0.01',
            '-p', 'valves.names:=[cyl1_intake_a]']
HERE = Path(__file__).resolve().parent


@pytest.fixture
def suite(tmp_path, ros_domain):
    """A sim in free_run and a planner with presolve:=false, as the suite starts them."""
    env = ros_env(ros_domain)
    procs = [NodeProcess(node_command('ctamd_sim', 'sim'), env,
                         tmp_path / 'sim.log', [*SIM_ARGS]).start(),
             NodeProcess(node_command('ctamd_planner', 'planner'), env,
                         tmp_path / 'planner.log', ['-p', 'presolve:=false', '-p', f'cache_dir:={tmp_path / "c"}']).start()]
    try:
        with RosHarness('isolation_local', ros_domain) as ros:
            states = ros.collect(EngineState, 'engine/state', LOCKSTEP_QOS)
            assert ros.spin_until(lambda: len(states) >= 3, STARTUP_TIMEOUT, alive=procs), 'no engine/state on localhost'
            assert ros.spin_until(lambda: '/planner/plan_trajectory' in dict(ros.node.get_service_names_and_types()),
                                  STARTUP_TIMEOUT, alive=procs), 'no planner service on localhost'
            yield procs, ros, states
    finally:
        for p in procs:
            p.stop()


# -- (a) sockets -------------------------------------------------------------------------

def udp_sockets(pids) -> list[tuple[int, str]]:
    """(pid, local address) of every UDP socket ``ss -lunp`` lists for ``pids``."""
    out = subprocess.run(['ss', '-lunpH'], capture_output=True, text=True, timeout=30, check=True).stdout
    got = []
    for line in out.splitlines():
        fields = line.split()
        if len(fields) < 5:
            continue
        addr = fields[3].rsplit(':', 1)[0].strip('[]').split('%', 1)[0]
        for pid in map(int, re.findall(r'pid=(\d+)', line)):
            if pid in pids:
                got.append((pid, addr))
                print('ss:', line)
    return got


def allowed(addr: str) -> bool:
    """Loopback, or a multicast group address.

    A socket bound to a group address (Fast DDS's discovery socket on 239.255.0.1)
    only receives datagrams sent to that group, and the profile joins the group on
    the loopback interface only (interfaceWhiteList 127.0.0.1); test (b) shows that
    nothing arrives from another interface.  0.0.0.0 / :: (every interface) and
    unicast LAN addresses are what must not appear.
    """
    ip = ipaddress.ip_address(addr)
    return ip.is_loopback or ip.is_multicast


def test_no_suite_socket_outside_loopback(suite):
    procs, _ros, _states = suite
    pids = {p.pid for p in procs}
    socks = udp_sockets(pids)
    print('ss -lunp, the suite nodes:', socks)
    assert {pid for pid, _ in socks} == pids, f'every node has UDP sockets: {socks}'
    bad = [(pid, a) for pid, a in socks if not allowed(a)]
    assert not bad, f'suite sockets bound outside loopback: {bad} (all: {socks})'


# -- (b) a participant on another interface -------------------------------------------

def _ip(*args, check=True):
    return subprocess.run(['ip', *args], capture_output=True, text=True, timeout=30, check=check)


@pytest.fixture
def netns():
    """A namespace with one end of a veth pair (10.203.N.2/30); the other end (10.203.N.1/30)
    stays here.  Deleted at teardown, whatever happened."""
    if os.geteuid() != 0:
        pytest.skip('network namespaces need root')
    if shutil.which('ip') is None:
        pytest.skip('no `ip` command')
    n = os.getpid() % 250 + 1
    ns, host_if, ns_if = f'ctamd_iso{os.getpid()}', f'ctv{os.getpid() % 100000}h', f'ctv{os.getpid() % 100000}n'
    try:
        r = _ip('netns', 'add', ns, check=False)
        if r.returncode != 0:
            pytest.skip(f'ip netns add is not permitted here: {r.stderr.strip()}')
        _ip('link', 'add', host_if, 'type', 'veth', 'peer', 'name', ns_if)
        _ip('link', 'set', ns_if, 'netns', ns)
        _ip('addr', 'add', f'10.203.{n}.1/30', 'dev', host_if)
        _ip('link', 'set', host_if, 'up', 'multicast', 'on')
        _ip('-n', ns, 'addr', 'add', f'10.203.{n}.2/30', 'dev', ns_if)
        _ip('-n', ns, 'link', 'set', ns_if, 'up', 'multicast', 'on')
        _ip('-n', ns, 'link', 'set', 'lo', 'up')
        _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', ns_if)
        yield ns, f'10.203.{n}.1'
    finally:
        _ip('link', 'del', host_if, check=False)
        _ip('netns', 'del', ns, check=False)


def plain_env(domain) -> dict:
    """A ROS environment without any isolation (what the issue's outsider runs)."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('FASTRTPS_DEFAULT_PROFILES_FILE', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY')}
    env.update(ROS_DOMAIN_ID=str(domain), CTAMD_ALLOW_NETWORK='1', PYTHONUNBUFFERED='1')
    return env


CONTROL_TALKER = '''
import rclpy, time
from std_msgs.msg import String
rclpy.init(); n = rclpy.create_node("netns_control"); p = n.create_publisher(String, "netns_control", 10)
t0 = time.monotonic()
while time.monotonic() - t0 < 120:
    p.publish(String(data="x")); rclpy.spin_once(n, timeout_sec=0.1)
'''


def probe_profile(path: Path, domain: int, host_addr: str) -> Path:
    """What an outsider does: announce itself by multicast and, by unicast, to the
    metatraffic port of every participant id 0..11 at this host's address (RTPS ports:
    7400 + 250 d + 10 + 2 id)."""
    peers = [f'<locator><udpv4><address>239.255.0.1</address><port>{7400 + 250 * domain}</port></udpv4></locator>']
    peers += [f'<locator><udpv4><address>{host_addr}</address><port>{7410 + 250 * domain + 2 * i}</port>'
              '</udpv4></locator>' for i in range(12)]
    path.write_text('<?xml version="1.0"?><profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">'
                    '<participant profile_name="outsider" is_default_profile="true"><rtps><builtin>'
                    f'<initialPeersList>{"".join(peers)}</initialPeersList></builtin></rtps></participant></profiles>')
    return path


def test_a_participant_on_another_interface_sees_nothing(netns, suite, ros_domain, tmp_path):
    """The namespace probe discovers a plain (unisolated) control talker on this host, so it
    can reach us at all, but none of the suite's topics and none of their data.  The veth
    exists before the suite starts (as a real network interface does)."""
    procs, ros, states = suite
    ns, host_addr = netns
    env = plain_env(ros_domain)
    probe_env = dict(env, FASTRTPS_DEFAULT_PROFILES_FILE=str(probe_profile(tmp_path / 'outsider.xml', ros_domain,
                                                                            host_addr)))
    # the control: a participant here without the profile, reachable over the veth
    control = NodeProcess([sys.executable, '-c', CONTROL_TALKER], env, tmp_path / 'control.log').start()
    probe = None
    try:
        probe = subprocess.Popen(['ip', 'netns', 'exec', ns, sys.executable, str(HERE / 'netns_probe.py'),
                                  '/netns_control', str(PROBE_WAIT_S)], env=probe_env, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        out, err = probe.communicate(timeout=8 * PROBE_WAIT_S + 60)
    finally:
        if probe is not None and probe.poll() is None:
            probe.kill()
            probe.wait(10)
        control.stop()
    assert probe.returncode == 0, err[-3000:]
    seen = json.loads(out.strip().splitlines()[-1])
    print('namespace probe:', seen)
    assert '/netns_control' in seen['topics'], f'the probe reached nothing at all (control missing): {seen}'
    leaked = [t for t in seen['topics'] if t != '/netns_control']
    assert not leaked, f'a participant on another interface sees the suite: {seen}'
    assert not any(c for t, c in seen['messages'].items() if t != '/netns_control'), seen
    # ... while localhost still works: the harness keeps receiving
    n = len(states)
    assert ros.spin_until(lambda: len(states) > n, 30.0, alive=procs), 'localhost stopped receiving'


# -- (c) the guard ----------------------------------------------------------------------

@pytest.mark.parametrize('case', ['no_profile', 'localhost_with_profile', 'profile_without_whitelist'])
def test_a_node_without_isolation_does_not_start(case, tmp_path, ros_domain):
    env = ros_env(ros_domain)
    env.pop('CTAMD_ALLOW_NETWORK', None)
    if case == 'no_profile':
        env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    elif case == 'localhost_with_profile':
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    else:
        bad = tmp_path / 'open.xml'
        bad.write_text('<profiles><participant profile_name="p" is_default_profile="true"><rtps>'
                       '<useBuiltinTransports>true</useBuiltinTransports></rtps></participant></profiles>')
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(bad)
    sim = NodeProcess(node_command('ctamd_sim', 'sim'), env, tmp_path / 'sim.log',
                      SIM_ARGS).start()
    try:
        rc = sim.wait(STARTUP_TIMEOUT)
    except subprocess.TimeoutExpired:
        rc = None
    finally:
        sim.stop()
    assert rc == 2, f'exit {rc}:\n{sim.log()[-2000:]}'
    lines = [ln for ln in sim.log().splitlines() if ln.strip()]
    assert len(lines) == 1 and 'network isolation' in lines[0], sim.log()


def test_the_opt_out_starts_with_a_warning(tmp_path, ros_domain):
    env = ros_env(ros_domain, {'CTAMD_ALLOW_NETWORK': '1'})
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    sim = NodeProcess(node_command('ctamd_sim', 'sim'), env, tmp_path / 'sim.log',
                      SIM_ARGS).start()
    try:
        sim.wait_for_log('WARNING: CTAMD_ALLOW_NETWORK=1', STARTUP_TIMEOUT)
        time.sleep(1.0)
        assert sim.alive(), sim.log()
    finally:
        assert sim.stop() == 0, sim.log()[-2000:]
