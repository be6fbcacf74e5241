name: robot_arm
description: The 2-link arm held at one pose, watched on joint_1's angle; joint_1 loses 20 % of its stiffness at 30 s.
duration_s: 60
real_time_factor: 1.0
time_source: arm_sim
record: all
nodes:
  - executable: arm_sim
    params: {sample_rate_hz: 500.0, block_size: 25, poses_rad: [0.3, 1.6]}
  - executable: diagnostics
    params: {input_type: joint_state, joint_names: [joint_1], joint_field: position,
             window_s: 10.0, baseline_windows: 2, band_min_hz: 10.0, band_max_hz: 80.0}
  - executable: recorder
events:
  - {at_s: 30, node: arm_sim, set: {joint_stiffness_factor: [0.8, 1.0]}, label: joint_1 stiffness loss}
