name: compactor_near_wall
description: Smart vibratory compactor making passes on heterogeneous fill next to a wall (its own time source).
duration_s: 90
real_time_factor: 5.0
time_source: compactor_sim
record: all
nodes:
  - executable: compactor_sim
    params: {smart_mode: true}
  - executable: recorder
