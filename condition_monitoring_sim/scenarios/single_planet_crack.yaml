name: single_planet_crack
description: Healthy, then planet 1's two meshes drop to half stiffness at 30 s; the planet pair splits.
duration_s: 60
real_time_factor: 4.0
time_source: gearbox_sim
record: all
params_file: single_planet_crack.yaml    # config/single_planet_crack.yaml: the nodes' parameters
nodes:
  - executable: gearbox_sim
  - executable: diagnostics
  - executable: recorder
events:
  # order sun_planet_1..3, ring_planet_1..3
  - {at_s: 30, node: gearbox_sim, set: {mesh_factors: [0.5, 1.0, 1.0, 0.5, 1.0, 1.0]}, label: crack}
