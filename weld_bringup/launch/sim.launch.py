"""ROS 2 launch file for a full ROS install: the same graph description as ``weld up``.

    ros2 launch weld_automation sim.launch.py [graph:=cell] [graph_file:=/path/to/graph.yaml]

It reads ``config/graphs/<graph>.yaml`` with :func:`weld_bringup.graph.load_graph`
and turns every node into a ``launch_ros.actions.Node``: parameter files and
inline parameters, remappings, environment, ``respawn`` for ``restart`` and
a shutdown of the launch when a ``required`` node exits. Only importable
where launch and launch_ros are installed.
"""

from pathlib import Path

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from weld_bringup.graph import load_graph

PACKAGE = 'weld_automation'


def _nodes(context, *args, **kwargs):
    graph_file = LaunchConfiguration('graph_file').perform(context)
    if not graph_file:
        share = Path(get_package_share_directory(PACKAGE))
        graph_file = str(share / 'config' / 'graphs' / f'{LaunchConfiguration("graph").perform(context)}.yaml')
    graph = load_graph(graph_file)
    actions = []
    for spec in graph.nodes:
        actions.append(Node(
            package=PACKAGE, executable=spec.executable, name=spec.name,
            namespace=spec.namespace or None, output='screen', emulate_tty=True,
            # graph-wide first, then the files, then the node's own values (later wins)
            parameters=[dict(graph.parameters), *[str(p) for p in spec.parameter_files],
                        dict(spec.parameters)],
            remappings=list(spec.remappings),
            additional_env={**graph.env, **spec.env},
            respawn=spec.restart, respawn_delay=spec.restart_delay_s,
            on_exit=[EmitEvent(event=Shutdown(reason=f'required node {spec.name} exited'))]
            if spec.required else None))
    return actions


def generate_launch_description() -> LaunchDescription:
    """The graph named by the ``graph`` argument (default ``sim``)."""
    return LaunchDescription([
        DeclareLaunchArgument('graph', default_value='sim', description='graph name: sim or cell'),
        DeclareLaunchArgument('graph_file', default_value='',
                              description='a graph YAML file (overrides graph)'),
        OpaqueFunction(function=_nodes),
    ])
