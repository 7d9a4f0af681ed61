"""ros2 launch ctamd_bringup engine.launch.py [profile:=...] [method:=...] [topology:=...] [record:=true]

The same nodes, in the same order and with the same YAML, as the supervisor
(`ctamd_bringup.engine`): both come from ctamd_bringup.suite.
"""
import tempfile
from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ctamd_bringup.profile import SpeedProfile
from ctamd_runtime.network import isolate, opted_out
from ctamd_bringup.suite import default_params_file, suite_nodes, write_run_params

ARGS = {
    'params': ('', 'engine YAML ("" = ctamd_bringup/config/engine.yaml)'),
    'profile': ('', 'speed profile "RPM:S,RPM~S,..." or YAML; "" = none (publish engine/command yourself)'),
    'method': ('nelder_mead', 'trajectory kind: nelder_mead | baseline | reference'),
    'topology': ('', 'drive topology ("" = the YAML\'s): h_bridge | asymmetric_half_bridge | single_switch'),
    'record': ('false', 'record a bag with the suite recorder'),
    'bag': ('', 'bag folder when record:=true ("" = bags/run_<date-time>)'),
}


def _nodes(context):
    arg = {k: LaunchConfiguration(k).perform(context) for k in ARGS}
    run_dir = Path(tempfile.mkdtemp(prefix='ctamd_launch_'))
    initial = SpeedProfile.load(arg['profile']).speed(0.0) if arg['profile'] else None
    params = write_run_params(arg['params'] or default_params_file(), run_dir / 'engine.yaml',
                              method=arg['method'] or None, topology=arg['topology'] or None, initial_rpm=initial)
    record = arg['record'].lower() in ('true', '1', 'yes')
    bag = (arg['bag'] or 'bags/run_' + run_dir.name) if record else None
    return [Node(package=s.package, executable=s.executable, name=s.name, output='screen',
                 parameters=[str(params), s.parameters])
            for s in suite_nodes(profile=arg['profile'] or None, bag_path=bag)]


def _isolation():
    """The Fast DDS loopback profile for every node (ctamd_runtime.network; none under CTAMD_ALLOW_NETWORK=1)."""
    return [] if opted_out() else [SetEnvironmentVariable(k, v) for k, v in isolate({}).items()]


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in ARGS.items()]
        + _isolation() + [OpaqueFunction(function=_nodes)])
