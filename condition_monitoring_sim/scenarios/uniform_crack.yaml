name: uniform_crack
description: Healthy, then every mesh loses 20 % of its stiffness at 30 s (the paper's Table 2); ERROR expected.
duration_s: 60
real_time_factor: 4.0
time_source: gearbox_sim
record: all
params_file: uniform_crack.yaml    # config/uniform_crack.yaml: the nodes' parameters
nodes:
  - executable: gearbox_sim
  - executable: diagnostics
  - executable: recorder
events:
  - {at_s: 30, node: gearbox_sim, set: {mesh_stiffness_factor: 0.8}, label: crack}
