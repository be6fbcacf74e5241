name: healthy
description: Healthy 3-planet gearbox with 5 % sensor noise; the diagnostics must stay OK.
duration_s: 60
real_time_factor: 4.0
time_source: gearbox_sim
record: all
params_file: healthy.yaml    # config/healthy.yaml: the nodes' parameters
nodes:
  - executable: gearbox_sim
  - executable: diagnostics
  - executable: recorder
