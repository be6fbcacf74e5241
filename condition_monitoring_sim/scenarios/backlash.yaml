name: backlash
description: Backlash b = 0.1 mm on every mesh (the paper's eq 24) switched on at 30 s under the default load (100 N*m); the static mesh deflection (8 um) keeps the teeth in contact almost always (gap < 1 % of the time) - see rattle for an active backlash.
duration_s: 60
real_time_factor: 2.0
time_source: gearbox_sim
record: all
params_file: backlash.yaml    # config/backlash.yaml: the nodes' parameters
nodes:
  - executable: gearbox_sim
  - executable: diagnostics
  - executable: recorder
events:
  - {at_s: 30, node: gearbox_sim, set: {backlash_enabled: true, backlash_mm: 0.1}, label: fault}
