# Parameters of the scenario rattle (condition_monitoring_sim/scenarios/rattle.yaml),
# in ROS 2 --params-file format: ros2 run condition_monitoring_sim <node> --ros-args
#   --params-file config/rattle.yaml
/gearbox_sim:
  ros__parameters:
    sample_rate_hz: 5000.0
    noise_rel: 0.02
    seed: 5
    backlash_enabled: true
    backlash_mm: 0.1
    mean_torque_nm: 10.0
    torque_psd_nm2_per_hz: 20.0
/diagnostics:
  ros__parameters:
    hardware_id: gearbox_1
