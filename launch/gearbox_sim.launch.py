"""Start the planetary-gearbox simulator.

    ros2 launch condition_monitoring_sim gearbox_sim.launch.py \
        sample_rate_hz:=10000.0 real_time_factor:=1.0 mesh_stiffness_factor:=0.8

Every argument is passed to the node as the parameter of the same name
(`gearbox_sim --help` lists them all); other parameters can be changed at run
time with `ros2 param set /gearbox_sim <name> <value>`.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from cm_base.plugins import plugin

# the node's plugin (cm_base.plugins): its executable, node name and parameter table
PLUGIN = plugin('gearbox_sim')
TABLE = PLUGIN.table
# the arguments offered; default and description come from the node's parameter table
ARGUMENTS = ('sample_rate_hz', 'block_size', 'real_time_factor', 'publish_clock', 'n_planets',
             'mesh_stiffness_factor', 'backlash_enabled', 'noise_rel', 'seed')


def generate_launch_description():
    args = [DeclareLaunchArgument(name, default_value=TABLE.launch_default(name),
                                  description=TABLE[name].description)
            for name in ARGUMENTS]
    node = Node(
        package='condition_monitoring_sim',
        executable=PLUGIN.executable,
        name=TABLE.node,
        output='screen',
        emulate_tty=True,
        # values are YAML-parsed by launch_ros: '5000.0' -> double, 'true' -> bool
        parameters=[{name: LaunchConfiguration(name) for name in ARGUMENTS}],
    )
    return LaunchDescription(args + [node])
