"""Start a scenario of the package's library (or a scenario file) as a ROS launch.

    ros2 launch condition_monitoring_sim scenario.launch.py scenario:=uniform_crack

Mirrors `cm_sim run SCENARIO`: the same nodes, names, namespaces and
parameters (condition_monitoring_sim.scenario.launch_plan). Events are sent
with `ros2 param set` from launch timers, which count wall time: an event at
sim time t fires after t / real_time_factor seconds, so it lands near, not
exactly on, its sim time (`cm_sim run` holds the stream to place it exactly).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction, TimerAction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from condition_monitoring_sim.scenario import launch_plan, load_scenario
from condition_monitoring_sim.graph import param_text


def _actions(context):
    scenario = load_scenario(LaunchConfiguration('scenario').perform(context))
    nodes, timed = launch_plan(scenario)
    actions = [Node(package=n['package'], executable=n['executable'], name=n['name'],
                    namespace=n['namespace'] or None, parameters=[n['parameters']],
                    remappings=n['remappings'], output='screen') for n in nodes]
    for delay_s, node, values in timed:
        actions.append(TimerAction(period=delay_s, actions=[
            ExecuteProcess(cmd=['ros2', 'param', 'set', '/' + node, k, param_text(v)],
                           output='screen') for k, v in values.items()]))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='healthy',
                              description='scenario library name or path to a YAML file'),
        OpaqueFunction(function=_actions),
    ])
