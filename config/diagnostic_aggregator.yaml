# Grouping of this package's statuses for diagnostic_aggregator (ROS 2 aggregator_node):
#   ros2 run diagnostic_aggregator aggregator_node --ros-args
#     --params-file config/diagnostic_aggregator.yaml
# Every node publishes one status per task, named '<ns>/<node>: <task>' (README,
# "Statuses"). A group's level is its worst status's, as cm_base.status.merge_tasks
# derives a node's overall level; each node appears inside its group by its name.
analyzers:
  ros__parameters:
    path: ConditionMonitoring
    monitors:            # diagnostics: modal tracking, sensor health, analysis load,
      type: diagnostic_aggregator/GenericAnalyzer    # input rate, bad input, audit
      path: Monitors
      contains: ['diagnostics: ']
    simulators:          # gearbox_sim: simulation, audit; compactor_sim: compaction, audit
      type: diagnostic_aggregator/GenericAnalyzer
      path: Simulators
      contains: ['gearbox_sim: ', 'compactor_sim: ']
    recording:           # recorder: bag, audit
      type: diagnostic_aggregator/GenericAnalyzer
      path: Recording
      contains: ['recorder: ']
