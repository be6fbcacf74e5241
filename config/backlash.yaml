# Parameters of the scenario backlash (condition_monitoring_sim/scenarios/backlash.yaml),
# in ROS 2 --params-file format: ros2 run condition_monitoring_sim <node> --ros-args
#   --params-file config/backlash.yaml
/gearbox_sim:
  ros__parameters:
    sample_rate_hz: 5000.0
    noise_rel: 0.02
    seed: 4
/diagnostics:
  ros__parameters:
    hardware_id: gearbox_1
