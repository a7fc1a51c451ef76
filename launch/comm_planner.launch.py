"""Launch the comm_planner node suite on a real ROS 2 install (needs the `launch` packages).

    ros2 launch comm_planner comm_planner.launch.py bag:=/path/to/bags/S001 rate:=1.0

Starts the same four nodes with the same parameter files as `comm-planner run` (which exists
because `launch` is not on PyPI): perception_replay, belief_updater, planner, comm_monitor.
Arguments: bag, rate, weights (planner / belief_updater weights_path; '' = shipped default),
record (comm_monitor record_path; '' = none), as_fast (true/false), loop (true/false),
namespace, foxglove (true/false: also start foxglove_bridge) and foxglove_port (8765).
Every node but the replay runs on sim time (/clock from the replay). The planner and the belief
updater are managed nodes (comm_planner/nodes/lifecycle.py) started with autostart false: this
file configures them when they start and activates each when it reaches `inactive`, as
`comm-planner run` does; a configure that fails (bad weights) leaves the node unconfigured, its
status says why, and the replay waits for subscribers that never come.
"""
from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
import lifecycle_msgs.msg
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.event_handlers import OnProcessExit, OnProcessStart
from launch.events import Shutdown
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    share = get_package_share_directory('comm_planner')

    def params(name: str) -> str:
        return os.path.join(share, 'config', f'{name}.params.yaml')

    args = [
        DeclareLaunchArgument('bag', default_value='bags',
                              description='pair bag folder, or a folder of them'),
        DeclareLaunchArgument('rate', default_value='1.0', description='x the log rate'),
        DeclareLaunchArgument('weights', default_value='', description='weights file'),
        DeclareLaunchArgument('record', default_value='', description='MCAP folder to record'),
        DeclareLaunchArgument('as_fast', default_value='false',
                              description='replay as fast as the planner answers'),
        DeclareLaunchArgument('loop', default_value='false', description='loop the bags'),
        DeclareLaunchArgument('namespace', default_value='', description='node namespace'),
        DeclareLaunchArgument('foxglove', default_value='false',
                              description='serve every topic to Foxglove (foxglove_bridge)'),
        DeclareLaunchArgument('foxglove_port', default_value='8765',
                              description='port of the Foxglove WebSocket server'),
    ]
    ns = LaunchConfiguration('namespace')
    weights = ParameterValue(LaunchConfiguration('weights'), value_type=str)
    sim = {'use_sim_time': True}
    managed = {'use_sim_time': True, 'autostart': False}   # this file drives their lifecycle
    replay = Node(
        package='comm_planner', executable='perception_replay', name='perception_replay',
        namespace=ns, output='screen',
        parameters=[params('perception_replay'), {
            'bag': ParameterValue(LaunchConfiguration('bag'), value_type=str),
            'rate': ParameterValue(LaunchConfiguration('rate'), value_type=float),
            'as_fast_as_planner': ParameterValue(LaunchConfiguration('as_fast'), value_type=bool),
            'loop': ParameterValue(LaunchConfiguration('loop'), value_type=bool),
            'wait_for_subscribers': 2}])
    nodes = [
        belief_updater := LifecycleNode(
            package='comm_planner', executable='belief_updater', name='belief_updater',
            namespace=ns, output='screen',
            parameters=[params('belief_updater'), managed, {'weights_path': weights}]),
        planner := LifecycleNode(
            package='comm_planner', executable='planner', name='planner', namespace=ns,
            output='screen', parameters=[params('planner'), managed, {'weights_path': weights}]),
        Node(package='comm_planner', executable='comm_monitor', name='comm_monitor',
             namespace=ns, output='screen',
             parameters=[params('comm_monitor'), sim, {
                 'record_path': ParameterValue(LaunchConfiguration('record'), value_type=str)}]),
        Node(package='comm_planner', executable='foxglove_bridge', name='foxglove_bridge',
             namespace=ns, output='screen', condition=IfCondition(LaunchConfiguration('foxglove')),
             parameters=[sim, {'port': ParameterValue(LaunchConfiguration('foxglove_port'),
                                                      value_type=int)}]),
        replay,
    ]
    # end of the bag (replay exits): shut the suite down, as `comm-planner run --once` does
    stop = RegisterEventHandler(OnProcessExit(target_action=replay,
                                              on_exit=[EmitEvent(event=Shutdown())]))
    lifecycle = [h for node in (belief_updater, planner) for h in lifecycle_handlers(node)]
    return LaunchDescription([*args, *nodes, stop, *lifecycle])


def lifecycle_handlers(node: LifecycleNode) -> list[RegisterEventHandler]:
    """configure `node` when its process starts; activate it when it reaches inactive."""
    def change(transition_id: int) -> EmitEvent:
        return EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                           transition_id=transition_id))
    return [
        RegisterEventHandler(OnProcessStart(
            target_action=node,
            on_start=[change(lifecycle_msgs.msg.Transition.TRANSITION_CONFIGURE)])),
        RegisterEventHandler(OnStateTransition(
            target_lifecycle_node=node, start_state='configuring', goal_state='inactive',
            entities=[change(lifecycle_msgs.msg.Transition.TRANSITION_ACTIVATE)])),
    ]
