name: rattle
description: Gear rattle - backlash b = 0.1 mm on every mesh (eq 24) from the start, a light mean torque (10 N*m) and a strong broadband fluctuation (20 N^2*m^2/Hz), so the teeth fly through the gap most of the time and strike their back flanks; benchmarks/bench_gearbox.py prints the gap fraction and impact rate.
duration_s: 40
real_time_factor: 2.0
time_source: gearbox_sim
record: all
nodes:
  - executable: gearbox_sim
    params: {sample_rate_hz: 5000.0, noise_rel: 0.02, seed: 5, backlash_enabled: true,
             backlash_mm: 0.1, mean_torque_nm: 10.0, torque_psd_nm2_per_hz: 20.0}
  - executable: diagnostics
    params: {hardware_id: gearbox_1}
  - executable: recorder
