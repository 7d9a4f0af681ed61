"""ros2 launch ctamd_bringup engine.launch.py [profile:=...] [method:=...] [topology:=...] [record:=true] [composed:=true]

The same nodes, in the same order and with the same YAML, as the supervisor
(`ctamd_bringup.engine`): both come from ctamd_bringup.suite.  The run's YAML is
written to a temporary folder removed when launch exits.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from ctamd_bringup.launch_run import launch_run
from ctamd_runtime.network import isolate, opted_out

ARGS = {
    'params': ('', 'engine YAML ("" = ctamd_bringup/config/engine.yaml)'),
    'profile': ('', 'speed profile "RPM:S,RPM~S,..." or YAML; "" = none (publish engine/command yourself)'),
    'method': ('nelder_mead', 'trajectory kind: nelder_mead | baseline | reference'),
    'topology': ('', 'drive topology ("" = the YAML\'s): h_bridge | asymmetric_half_bridge | single_switch'),
    'record': ('false', 'record a bag with the suite recorder: true | false'),
    'bag': ('', 'bag folder when record:=true ("" = bags/run_<date-time>)'),
    'composed': ('false', 'the composed engine (driver and sim in one process) instead of the lock-step pair: '
                 'true | false'),
}


def _nodes(context):
    # the logic is ctamd_bringup.launch_run (plain Python, tested without launch)
    run = launch_run({k: LaunchConfiguration(k).perform(context) for k in ARGS})
    return [Node(package=s.package, executable=s.executable, name=s.name, output='screen',
                 parameters=[str(run.params), s.parameters])
            for s in run.nodes]


def _isolation():
    """The Fast DDS loopback profile for every node (ctamd_runtime.network; none under CTAMD_ALLOW_NETWORK=1)."""
    return [] if opted_out() else [SetEnvironmentVariable(k, v) for k, v in isolate({}).items()]


def generate_launch_description():
    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=v, description=d) for k, (v, d) in ARGS.items()]
        + _isolation() + [OpaqueFunction(function=_nodes)])
