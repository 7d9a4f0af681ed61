"""What `ros2 param describe` shows for every parameter of every node: its schema's type, range and flag.

One test per node in ctamd_runtime.gen_params.NODES (the one list of nodes with a
schema): the installed executable is started, its describe_parameters service is
asked for every name in the schema, and each descriptor's type, read-only flag
(read-only unless the schema marks it live) and numeric range must match.
"""
from __future__ import annotations

import math
import os

import pytest

from ctamd_testing.process import NodeProcess, node_command, ros_env
from ctamd_testing.ros import RosHarness

pytest.importorskip('rclpy')
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rcl_interfaces.srv import DescribeParameters  # noqa: E402

from ctamd_runtime.gen_params import NODES  # noqa: E402

TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
         'float': ParameterType.PARAMETER_DOUBLE, 'str': ParameterType.PARAMETER_STRING,
         'int[]': ParameterType.PARAMETER_INTEGER_ARRAY, 'float[]': ParameterType.PARAMETER_DOUBLE_ARRAY,
         'str[]': ParameterType.PARAMETER_STRING_ARRAY}
# how each node is started so that it stays up without the rest of the suite
START = {
    'sim': ('ctamd_sim', 'sim', ['mode:=free_run', 'valves.names:=[cyl1_intake_a]']),
    'recorder': ('ctamd_bringup', 'recorder', ['use_sim_time:=true']),
    'speed_profile': ('ctamd_bringup', 'speed_profile', ['use_sim_time:=true']),
    'planner': ('ctamd_planner', 'planner', ['presolve:=false']),
    'driver': ('ctamd_driver', 'driver', []),
    # no planner here: it would start its loop after planner_wait_s
    'composed': ('ctamd_bringup', 'composed', ['planner_wait_s:=3600.0']),
}


def test_every_node_with_a_schema_is_covered():
    assert {n.node for n in NODES} == set(START)


@pytest.mark.parametrize('entry', NODES, ids=[n.node for n in NODES])
def test_describe_matches_the_schema(entry, tmp_path):
    package, executable, args = START[entry.node]
    if entry.node == 'recorder':
        args = args + [f'bag_path:={tmp_path / "bag"}']
    schema = entry.load()
    domain = int(os.environ['ROS_DOMAIN_ID'])
    proc = NodeProcess(node_command(package, executable), ros_env(domain), tmp_path / f'{executable}.log',
                       [*[a for kv in args for a in ('-p', kv)]]).start()
    h = RosHarness('describe_client', domain)
    try:
        cli = h.client(DescribeParameters, f'/{entry.node}/describe_parameters')
        assert h.wait_for_service(cli, 120.0), proc.log()[-3000:]
        names = [p.name for p in schema]
        got = {d.name: d for d in h.call(cli, DescribeParameters.Request(names=names), 120.0, attempts=6).descriptors}
        assert set(names) <= set(got), sorted(set(names) - set(got))
        for p in schema:
            d = got[p.name]
            if p.default is not None:               # an optional model.* override is declared untyped
                assert d.type == TYPES[p.type_name], (p.name, d.type)
            assert d.read_only == (not p.live), p.name
            assert p.description.split(' (')[0][:20] in d.description, (p.name, d.description)
            ranges = list(d.floating_point_range) + list(d.integer_range)
            # ROS ranges exist for scalars only; a list's element range is the schema's own check
            if p.type_name in ('int', 'float') and (p.lo is not None or p.hi is not None):
                assert len(ranges) == 1, (p.name, ranges)
                lo, hi = ranges[0].from_value, ranges[0].to_value
                open_lo, open_hi = (-1e300, 1e300) if p.type_name == 'float' else (-2 ** 62, 2 ** 62)
                assert lo <= open_lo if p.lo is None else math.isclose(lo, p.lo), (p.name, lo, p.lo)
                assert hi >= open_hi if p.hi is None else math.isclose(hi, p.hi), (p.name, hi, p.hi)
        assert proc.alive()
    finally:
        h.close()
        rc = proc.stop()
    assert rc == 0, proc.log()[-3000:]
