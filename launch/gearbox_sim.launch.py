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

# argument name -> (default text, description); each becomes a node parameter
ARGUMENTS = {
    'sample_rate_hz': ('5000.0', 'samples per second of the vibration stream'),
    'block_size': ('100', 'samples per gearbox/vibration message'),
    'real_time_factor': ('1.0', 'sim seconds per wall second; 0 = as fast as possible'),
    'publish_clock': ('true', 'publish /clock (the simulator is the time source)'),
    'n_planets': ('3', 'number of planets'),
    'mesh_stiffness_factor': ('1.0', 'uniform mesh-stiffness factor (paper Table 2: 0.8)'),
    'backlash_enabled': ('false', 'backlash nonlinearity on every mesh (eq 24)'),
    'noise_rel': ('0.0', "sensor noise SD relative to each channel's SD over the block"),
    'seed': ('0', 'random seed of excitation and noise'),
}


def generate_launch_description():
    args = [DeclareLaunchArgument(name, default_value=default, description=text)
            for name, (default, text) in ARGUMENTS.items()]
    node = Node(
        package='condition_monitoring_sim',
        executable='gearbox_sim',
        name='gearbox_sim',
        output='screen',
        emulate_tty=True,
        # values are YAML-parsed by launch_ros: '5000.0' -> double, 'true' -> bool
        parameters=[{name: LaunchConfiguration(name) for name in ARGUMENTS}],
    )
    return LaunchDescription(args + [node])
