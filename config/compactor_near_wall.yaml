# Parameters of the scenario compactor_near_wall (condition_monitoring_sim/scenarios/compactor_near_wall.yaml),
# in ROS 2 --params-file format: ros2 run condition_monitoring_sim <node> --ros-args
#   --params-file config/compactor_near_wall.yaml
/compactor_sim:
  ros__parameters:
    smart_mode: true
