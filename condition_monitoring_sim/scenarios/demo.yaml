name: demo
description: The whole graph on sim time - healthy gearbox, the paper's Table 2 crack part-way through (40 s unless --crack-at), and a smart compactor making passes near a wall - recorded to bags/.
duration_s: 80
real_time_factor: 4.0
time_source: gearbox_sim
record: all
nodes:
  - executable: gearbox_sim
    params: {sample_rate_hz: 5000.0, noise_rel: 0.05, seed: 7}
  - executable: diagnostics
    # 4 statuses per wall s: at 4x real time, one per simulated second
    params: {hardware_id: gearbox_1, publish_period_s: 0.25}
  - executable: compactor_sim
    params: {smart_mode: true, real_time_factor: 4.0}
  - executable: recorder
events:
  - {at_s: 40, node: gearbox_sim, set: {mesh_stiffness_factor: 0.8}, label: crack}
