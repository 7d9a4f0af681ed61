"""Issue 12 item 4: node names, service names and executable names agree.

Each node is started as ``ros2 run PKG EXE`` starts it (the console script
<prefix>/lib/PKG/EXE, no remap) with a params file holding only the section
named like the node (the engine YAML's sections: sim, driver, planner; the
bringup's recorder and speed_profile).  The node must come up under that
name, take a value from that section, and offer its services in its private
namespace (``/driver/enable``, not ``/enable``).  The driver's planner client
is ``planner/plan_trajectory`` (relative): /planner/plan_trajectory in the
root namespace, /<ns>/planner/plan_trajectory under a namespace.
"""
from __future__ import annotations

import pytest
import yaml
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

from ctamd_testing.process import NodeProcess, executable_path, ros_env

TIMEOUT = 90.0

# executable: (package, a key of its YAML section and the non-default value put there, its own services)
NODES = {
    'sim': ('ctamd_sim', ('joint_states_every', 7), {'/sim/set_fault'}),
    'driver': ('ctamd_driver', ('controller_state_decimation', 7), {'/driver/enable', '/driver/reset_faults'}),
    'planner': ('ctamd_planner', ('max_evaluations', 777), {'/planner/plan_trajectory'}),
    'recorder': ('ctamd_bringup', ('depth', 777), set()),
    'speed_profile': ('ctamd_bringup', ('period_s', 0.007), set()),
}
EXTRA = {  # what a node needs to start quietly here (in the same section)
    'sim': {'mode': 'free_run', 'valves.names': ['cyl1_intake_a']},
    'planner': {'presolve': False},
}
RCLPY_SERVICES = {'describe_parameters', 'get_parameter_types', 'get_parameters', 'list_parameters',
                  'set_parameters', 'set_parameters_atomically', 'get_type_description'}   # every rclpy node's
ROOT_SERVICES = {'/enable', '/reset_faults', '/set_fault', '/plan_trajectory'}


def _start(tmp_path, domain, exe, ns: str = ''):
    package, (key, value), _ = NODES[exe]
    params = tmp_path / f'{exe}.yaml'
    section = {key: value, **EXTRA.get(exe, {})}
    if exe == 'recorder':
        section['bag_path'] = str(tmp_path / 'bag')
    params.write_text(yaml.safe_dump({exe: {'ros__parameters': section}}))
    cmd = [str(executable_path(package, exe))]          # what `ros2 run PACKAGE EXE` runs
    args = ['--params-file', str(params)] + (['-r', f'__ns:={ns}'] if ns else [])
    return NodeProcess(cmd, ros_env(domain), tmp_path / f'{exe}.log', args).start()


def _nodes(ros):
    return set(ros.node.get_node_names_and_namespaces())


@pytest.mark.parametrize('exe', list(NODES))
def test_a_node_run_without_remap_takes_its_section_and_serves_in_its_namespace(exe, tmp_path, ros, ros_domain):
    package, (key, value), own = NODES[exe]
    node = _start(tmp_path, ros_domain, exe)
    try:
        assert ros.spin_until(lambda: (exe, '/') in _nodes(ros), TIMEOUT, alive=[node]), \
            f'no node /{exe}; nodes: {sorted(_nodes(ros))}\n{node.log()}'
        cli = ros.client(GetParameters, f'/{exe}/get_parameters')
        got = ros.call(cli, GetParameters.Request(names=[key]), TIMEOUT, attempts=3).values[0]
        assert parameter_value_to_python(got) == value, f'{key} of the `{exe}:` section not applied: {got}\n{node.log()}'

        def services():
            return {n for n, _ in ros.node.get_service_names_and_types_by_node(exe, '/')}
        assert ros.spin_until(lambda: own <= services(), TIMEOUT, alive=[node]), sorted(services())
        assert not services() & ROOT_SERVICES, sorted(services())
        mine = {s for s in services() if s.rsplit('/', 1)[-1] not in RCLPY_SERVICES}
        assert mine == own, sorted(mine)
        if exe == 'driver':
            clients = {n for n, _ in ros.node.get_client_names_and_types_by_node(exe, '/')}
            assert '/planner/plan_trajectory' in clients, sorted(clients)
    finally:
        assert node.stop() == 0, node.log()


def test_the_driver_planner_client_follows_a_namespace(tmp_path, ros, ros_domain):
    node = _start(tmp_path, ros_domain, 'driver', ns='/eng')
    try:
        def clients():
            if ('driver', '/eng') not in _nodes(ros):
                return set()
            return {n for n, _ in ros.node.get_client_names_and_types_by_node('driver', '/eng')}
        assert ros.spin_until(lambda: '/eng/planner/plan_trajectory' in clients(), TIMEOUT, alive=[node]), \
            sorted(clients())
        services = {n for n, _ in ros.node.get_service_names_and_types_by_node('driver', '/eng')}
        assert {'/eng/driver/enable', '/eng/driver/reset_faults'} <= services, sorted(services)
    finally:
        assert node.stop() == 0, node.log()
