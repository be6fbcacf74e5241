name: compactor_near_wall
description: Smart vibratory compactor making passes on heterogeneous fill next to a wall (its own time source).
duration_s: 90
real_time_factor: 5.0
time_source: compactor_sim
record: all
params_file: compactor_near_wall.yaml    # config/compactor_near_wall.yaml: the nodes' parameters
nodes:
  - executable: compactor_sim
  - executable: recorder
