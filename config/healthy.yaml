# Parameters of the scenario healthy (condition_monitoring_sim/scenarios/healthy.yaml),
# in ROS 2 --params-file format: ros2 run condition_monitoring_sim <node> --ros-args
#   --params-file config/healthy.yaml
/gearbox_sim:
  ros__parameters:
    sample_rate_hz: 5000.0
    noise_rel: 0.05
    seed: 1
/diagnostics:
  ros__parameters:
    hardware_id: gearbox_1
