"""The launch file and the supervisor start the same nodes with the same YAML.

There is no launch wheel on PyPI, so ``launch``/``launch_ros`` are stood in by
recording fakes; what is checked is the launch file's own logic.
"""
import importlib.util
import sys
import types
from pathlib import Path

import yaml

from ctamd_bringup.suite import suite_nodes

LAUNCH = Path(__file__).resolve().parents[1] / 'launch' / 'engine.launch.py'
BASE = Path(__file__).resolve().parents[1] / 'config' / 'engine.yaml'


class _Recorder:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _Declare(_Recorder):
    pass


class _SetEnv(_Recorder):
    pass


def _load_launch(monkeypatch, args):
    launch = types.ModuleType('launch')
    launch.LaunchDescription = _Recorder
    actions = types.ModuleType('launch.actions')
    actions.DeclareLaunchArgument = _Declare
    actions.OpaqueFunction = _Recorder
    actions.SetEnvironmentVariable = _SetEnv
    subs = types.ModuleType('launch.substitutions')

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]
    subs.LaunchConfiguration = LaunchConfiguration
    launch_ros = types.ModuleType('launch_ros')
    ros_actions = types.ModuleType('launch_ros.actions')
    ros_actions.Node = _Recorder
    for name, mod in {'launch': launch, 'launch.actions': actions, 'launch.substitutions': subs,
                      'launch_ros': launch_ros, 'launch_ros.actions': ros_actions}.items():
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location('engine_launch', LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    desc = mod.generate_launch_description()
    entities = desc.args[0]
    declared = {e.args[0]: e.kwargs['default_value'] for e in entities if isinstance(e, _Declare)}
    env = dict(e.args for e in entities if isinstance(e, _SetEnv))
    assert env.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'SYSTEM_DEFAULT'     # with the loopback profile:
    assert env.get('FASTRTPS_DEFAULT_PROFILES_FILE', '').endswith('fastdds_loopback.xml')   # issue 12 item 21
    context = {**declared, **args}
    return entities[-1].kwargs['function'](context)


def test_launch_starts_the_supervisors_nodes(monkeypatch):
    nodes = _load_launch(monkeypatch, {'params': str(BASE), 'profile': '1500:0.1', 'record': 'true',
                                       'bag': '/tmp/x', 'topology': 'single_switch', 'method': 'baseline'})
    expected = suite_nodes(profile='1500:0.1', bag_path='/tmp/x')
    got = [(n.kwargs['package'], n.kwargs['executable'], n.kwargs['name'], n.kwargs['parameters'][1])
           for n in nodes]
    assert got == [(s.package, s.executable, s.name, s.parameters) for s in expected]
    # All nodes share one derived YAML carrying the run's overrides.
    files = {n.kwargs['parameters'][0] for n in nodes}
    assert len(files) == 1
    doc = yaml.safe_load(Path(files.pop()).read_text())
    assert doc['/**']['ros__parameters']['model']['drive']['topology'] == 'single_switch'
    assert doc['driver']['ros__parameters']['plan_method'] == 'baseline'


def test_launch_without_profile_or_recording(monkeypatch):
    nodes = _load_launch(monkeypatch, {'params': str(BASE)})
    assert [n.kwargs['name'] for n in nodes] == [s.name for s in suite_nodes()]


def test_every_node_is_named_like_its_executable_and_its_engine_yaml_section():
    """ros2 run PKG NAME starts the node NAME, which reads the `NAME:` section (issue 12 item 4)."""
    nodes = suite_nodes(profile='3000:1', bag_path='bag')
    assert [(n.name, n.executable) for n in nodes] == [(n.name, n.name) for n in nodes]
    sections = set(yaml.safe_load(BASE.read_text())) - {'/**'}
    assert sections <= {n.name for n in nodes}, sections


def test_composed_true_starts_the_composed_engine_in_place_of_sim_and_driver(monkeypatch):
    from ctamd_bringup.suite import stop_order
    nodes = _load_launch(monkeypatch, {'params': str(BASE), 'profile': '1500:0.1', 'record': 'true',
                                       'bag': '/tmp/x', 'composed': 'true'})
    expected = suite_nodes(profile='1500:0.1', bag_path='/tmp/x', composed=True)
    assert [(n.kwargs['executable'], n.kwargs['parameters'][1]) for n in nodes] == \
        [(s.executable, s.parameters) for s in expected]
    assert [s.name for s in expected] == ['recorder', 'planner', 'composed', 'speed_profile']
    assert expected[2].parameters == {'wait_for_subscribers': 1}          # the recorder must not miss a step
    assert [s.name for s in stop_order(expected)][0] == 'composed'        # the source of every step stops first
    assert [s.name for s in stop_order(expected)][-1] == 'recorder'
    # the composed node reads the YAML's driver: and sim: sections itself
    assert {'driver', 'sim'} <= set(yaml.safe_load(BASE.read_text()))
