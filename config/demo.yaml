# Parameters of the scenario demo (condition_monitoring_sim/scenarios/demo.yaml),
# in ROS 2 --params-file format: ros2 run condition_monitoring_sim <node> --ros-args
#   --params-file config/demo.yaml
# diagnostics: 4 statuses per wall s (publish_period_s 0.25): at 4x real time, one per
# simulated second
/gearbox_sim:
  ros__parameters:
    sample_rate_hz: 5000.0
    noise_rel: 0.05
    seed: 7
/diagnostics:
  ros__parameters:
    hardware_id: gearbox_1
    publish_period_s: 0.25
/compactor_sim:
  ros__parameters:
    smart_mode: true
    real_time_factor: 4.0
