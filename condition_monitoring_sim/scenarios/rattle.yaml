name: rattle
description: Gear rattle - backlash b = 0.1 mm on every mesh (eq 24) from the start, a light mean torque (10 N*m) and a strong broadband fluctuation (20 N^2*m^2/Hz), so the teeth fly through the gap most of the time and strike their back flanks; benchmarks/bench_gearbox.py prints the gap fraction and impact rate.
duration_s: 40
real_time_factor: 2.0
time_source: gearbox_sim
record: all
params_file: rattle.yaml    # config/rattle.yaml: the nodes' parameters
nodes:
  - executable: gearbox_sim
  - executable: diagnostics
  - executable: recorder
