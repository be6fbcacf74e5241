name: uniform_crack
description: Healthy, then every mesh loses 20 % of its stiffness at 30 s (the paper's Table 2); ERROR expected.
duration_s: 60
real_time_factor: 4.0
time_source: gearbox_sim
record: all
nodes:
  - executable: gearbox_sim
    params: {sample_rate_hz: 5000.0, noise_rel: 0.05, seed: 2}
  - executable: diagnostics
    params: {hardware_id: gearbox_1}
  - executable: recorder
events:
  - {at_s: 30, node: gearbox_sim, set: {mesh_stiffness_factor: 0.8}, label: crack}
