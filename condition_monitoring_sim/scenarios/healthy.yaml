name: healthy
description: Healthy 3-planet gearbox with 5 % sensor noise; the diagnostics must stay OK.
duration_s: 60
real_time_factor: 4.0
time_source: gearbox_sim
record: all
nodes:
  - executable: gearbox_sim
    params: {sample_rate_hz: 5000.0, noise_rel: 0.05, seed: 1}
  - executable: diagnostics
    params: {hardware_id: gearbox_1}
  - executable: recorder
