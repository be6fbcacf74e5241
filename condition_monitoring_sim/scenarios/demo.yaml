name: demo
description: The whole graph on sim time - healthy gearbox, the paper's Table 2 crack part-way through (40 s unless --crack-at), and a smart compactor making passes near a wall - recorded to bags/.
duration_s: 80
real_time_factor: 4.0
time_source: gearbox_sim
record: all
params_file: demo.yaml    # config/demo.yaml: the nodes' parameters
nodes:
  - executable: gearbox_sim
  - executable: diagnostics
  - executable: compactor_sim
  - executable: recorder
events:
  - {at_s: 40, node: gearbox_sim, set: {mesh_stiffness_factor: 0.8}, label: crack}
