# Parameters of the scenario single_planet_crack (condition_monitoring_sim/scenarios/single_planet_crack.yaml),
# in ROS 2 --params-file format: ros2 run condition_monitoring_sim <node> --ros-args
#   --params-file config/single_planet_crack.yaml
/gearbox_sim:
  ros__parameters:
    sample_rate_hz: 5000.0
    noise_rel: 0.05
    seed: 3
/diagnostics:
  ros__parameters:
    hardware_id: gearbox_1
