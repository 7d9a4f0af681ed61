"""declare_schema / watch_schema on a real rclpy node, seen through the parameter services.

The describe and set requests go through rcl_interfaces' DescribeParameters and
SetParameters services from a client node, exactly what ``ros2 param describe``
and ``ros2 param set`` send.
"""
import pytest

rclpy = pytest.importorskip('rclpy')
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import DescribeParameters, SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from ctamd_runtime.run import declare_schema, run_node, watch_schema  # noqa: E402
from ctamd_runtime.schema import SHARED, ConfigError, Param, Schema  # noqa: E402


def _window(cfg):
    if cfg['win.end'] <= cfg['win.start']:
        raise ConfigError('win.end must exceed win.start')


SCHEMA = Schema('demo', (
    SHARED,
    Param('substeps', 4, 'RK4 sub-steps', lo=1, hi=256),
    Param('mode', 'lock_step', 'loop mode', choices=('lock_step', 'free_run')),
    Param('enabled', True, 'switch'),
    Param('grid', [1500.0, 6000.0], 'speed grid', unit='rpm', lo=0.0),
    Param('order', [1, 3, 4, 2], 'firing order'),
    Param('names', [''], "valves ([''] = all)"),
    Param('gain', 1.0, 'position gain', unit='1/s', lo=0.0, hi=100.0, live=True),
    Param('every', 10, 'publish every N steps', lo=0, live=True),
    Param('win.start', 90.0, 'window start', unit='deg', lo=0.0, hi=720.0, live=True),
    Param('win.end', 270.0, 'window end', unit='deg', lo=0.0, hi=720.0, live=True),
), check=_window)

TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
         'float': ParameterType.PARAMETER_DOUBLE, 'str': ParameterType.PARAMETER_STRING,
         'int[]': ParameterType.PARAMETER_INTEGER_ARRAY, 'float[]': ParameterType.PARAMETER_DOUBLE_ARRAY,
         'str[]': ParameterType.PARAMETER_STRING_ARRAY}


@pytest.fixture
def ctx():
    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    rclpy.shutdown(context=c)


def make(ctx, overrides=()):
    args = ['--ros-args'] + [a for kv in overrides for a in ('-p', kv)]
    node = rclpy.create_node('demo', context=ctx, cli_args=args)
    return node


class Client:
    """A second node calling the demo node's parameter services, as ros2cli does."""

    def __init__(self, ctx, target):
        self.node = rclpy.create_node('param_client', context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)
        self.ex.add_node(target)
        self.describe_cli = self.node.create_client(DescribeParameters, '/demo/describe_parameters')
        self.set_cli = self.node.create_client(SetParameters, '/demo/set_parameters')

    def call(self, cli, req):
        assert cli.wait_for_service(timeout_sec=30.0)
        fut = cli.call_async(req)
        self.ex.spin_until_future_complete(fut, timeout_sec=30.0)
        assert fut.done()
        return fut.result()

    def describe(self, names):
        return self.call(self.describe_cli, DescribeParameters.Request(names=list(names))).descriptors

    def set(self, name, **value):
        msg = ParameterMsg(name=name, value=ParameterValue(**value))
        return self.call(self.set_cli, SetParameters.Request(parameters=[msg])).results[0]

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()


def test_declared_values_are_the_validated_config(ctx):
    node = make(ctx, ['substeps:=8', 'grid:=[1000.0, 2000.0]', "names:=['cyl1_intake_a']",
                      'model.drive.bus_voltage:=36.0'])
    cfg = declare_schema(node, SCHEMA)
    assert cfg == SCHEMA.resolve({'substeps': 8, 'grid': [1000.0, 2000.0], 'names': ['cyl1_intake_a'],
                                  'model.drive.bus_voltage': 36.0})
    assert cfg['model.drive.topology'] is None and cfg['names'] == ['cyl1_intake_a']
    node.destroy_node()


def test_describe_shows_type_range_and_read_only_of_every_parameter(ctx):
    node = make(ctx)
    declare_schema(node, SCHEMA)
    cli = Client(ctx, node)
    try:
        got = {d.name: d for d in cli.describe([p.name for p in SCHEMA])}
        assert set(got) == {p.name for p in SCHEMA}
        for p in SCHEMA:
            d = got[p.name]
            assert d.type == TYPES[p.type_name], p.name
            assert d.read_only == (not p.live), p.name
            assert d.description.startswith(p.description) and (p.unit in d.description), p.name
            scalar_num = not p.is_list and p.scalar_type in (int, float)
            has_range = scalar_num and (p.lo is not None or p.hi is not None)
            rng = d.floating_point_range if p.scalar_type is float else d.integer_range
            assert bool(rng) == has_range, p.name
            if has_range and p.lo is not None:
                assert rng[0].from_value == p.lo, p.name
            if has_range and p.hi is not None:
                assert rng[0].to_value == p.hi, p.name
        assert got['mode'].additional_constraints == 'one of: lock_step, free_run'
        assert got['grid'].additional_constraints == 'each element ≥ 0.0'
        assert list(got['substeps'].integer_range)[0].to_value == 256
        assert got['use_sim_time'].read_only     # rclpy's own parameter, now described by the schema
    finally:
        cli.close()
        node.destroy_node()


def test_set_parameters_rejects_read_only_and_bad_values_and_applies_live_ones(ctx):
    node = make(ctx)
    declare_schema(node, SCHEMA)
    applied = []

    def apply(name, value):
        if name == 'every' and value == 7:
            raise ValueError('7 is unlucky')
        applied.append((name, value))

    watch_schema(node, SCHEMA, apply)
    cli = Client(ctx, node)
    D = ParameterType.PARAMETER_DOUBLE
    try:
        r = cli.set('substeps', type=ParameterType.PARAMETER_INTEGER, integer_value=2)
        assert not r.successful and 'read-only' in r.reason
        r = cli.set('use_sim_time', type=ParameterType.PARAMETER_BOOL, bool_value=True)
        assert not r.successful and 'read-only' in r.reason
        r = cli.set('gain', type=D, double_value=500.0)
        assert not r.successful and 'out of range' in r.reason
        r = cli.set('gain', type=D, double_value=float('nan'))
        assert not r.successful
        r = cli.set('win.end', type=D, double_value=45.0)
        assert not r.successful and 'win.end must exceed win.start' in r.reason
        r = cli.set('every', type=ParameterType.PARAMETER_INTEGER, integer_value=7)
        assert not r.successful and r.reason == '7 is unlucky'
        assert applied == []
        r = cli.set('gain', type=D, double_value=2.5)
        assert r.successful, r.reason
        r = cli.set('win.start', type=D, double_value=10.0)
        assert r.successful, r.reason
        assert applied == [('gain', 2.5), ('win.start', 10.0)]
        assert node.get_parameter('gain').value == 2.5
        assert node.get_parameter('substeps').value == 4
    finally:
        cli.close()
        node.destroy_node()


@pytest.mark.parametrize('overrides, match', [
    (['substeps:=0'], 'demo config substeps: .*out of range'),
    (['control_rate_hz:=20000'], 'demo config control_rate_hz: .*decimal point'),
    (['mode:=fast'], "demo config mode: must be one of"),
    (['win.start:=300.0', 'win.end:=200.0'], 'demo config: win.end must exceed win.start'),
    (['grid:=[-5.0]'], 'demo config grid: -5.0 is below the minimum'),
])
def test_bad_values_at_start_up_are_config_errors(ctx, overrides, match):
    node = make(ctx, overrides)
    with pytest.raises(ConfigError, match=match):
        declare_schema(node, SCHEMA)
    node.destroy_node()


def test_run_node_exits_2_with_one_line_on_a_config_error(capfd):
    def make_node():
        node = rclpy.create_node('demo')
        declare_schema(node, SCHEMA)
        return node
    code = run_node(make_node, name='demo', args=['--ros-args', '-p', 'mode:=fast'])
    assert code == 2
    err = capfd.readouterr().err.strip().splitlines()
    assert err == ["[demo] configuration error: demo config mode: must be one of ('lock_step', 'free_run'), "
                   "got 'fast'"]
