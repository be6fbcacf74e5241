"""Benchmark of the gearbox simulator: simulated seconds per wall-clock second at 10 kHz.

Runs, in one process on one core (BLAS threads pinned to 1):
  - the linear model (exact FOH discretisation, compiled diagonal recursion),
  - the backlash model (eq 21, 24; exponential PEC integrator),
  - a localised tooth crack (time-varying mesh stiffness, same integrator),
  - new (issue 15): a band-limited torque PSD (FIR), the healthy rectangular and
    cosine mesh waves, a planet crack on both meshes with the wave, and the
    `rattle` scenario (at its own 5 kHz), whose backlash figures (gap fraction,
    back-flank contacts) are printed below the table,
and, as the baseline, scipy.integrate.solve_ivp (RK45) on the same equations
(gearbox_sim.reference, max_step one sample, rtol 1e-6) over a short span.
Prints real-time factors, their ratio to solve_ivp and the rms difference
between the two solutions. Targets (issues 2, 15): >= 1000x real time linear,
>= 100x backlash; the ratios to solve_ivp carry the comparison when the
machine is loaded.

    .venv/bin/python benchmarks/bench_gearbox.py [--seconds 20] [--block 1000]
"""
import argparse
import os
import time

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')   # "on one core"

import numpy as np  # noqa: E402

from condition_monitoring_sim.scenario import load_scenario  # noqa: E402
from gearbox_sim.reference import reference_run  # noqa: E402
from gearbox_sim.simulator import GearboxSimulator, from_node_parameters  # noqa: E402

FS = 10000.0
CRACK = dict(mesh='sun_planet_1', depth=0.3, onset_s=0.0)
WAVE = dict(mesh_stiffness_variation=0.1, mean_torque_nm=500.0)
CASES = {
    'linear': dict(),
    'backlash': dict(backlash_enabled=True, backlash_mm=0.1),
    'backlash rattle': dict(backlash_enabled=True, backlash_mm=0.1, mean_torque_nm=20.0,
                            torque_psd_nm2_per_hz=0.72),
    'crack (localised)': dict(crack=CRACK),
    # issue 15
    'linear, torque band': dict(torque_band_hz=(20.0, 500.0)),
    'wave rectangular': dict(WAVE),
    'wave cosine': dict(WAVE, mesh_wave='cosine'),
    'planet crack + wave': dict(WAVE, crack=CRACK),
    'rattle scenario': dict(scenario='rattle'),
}
NEW = 'linear, torque band'


def make(case):
    kw = dict(CASES[case])
    crack = kw.pop('crack', None)
    scenario = kw.pop('scenario', None)
    if scenario:   # as the scenario's node would run, without sensor noise
        params = dict(load_scenario(scenario).node('gearbox_sim').params, noise_rel=0.0, seed=1)
        return from_node_parameters(params)
    sim = GearboxSimulator(sample_rate_hz=FS, seed=1, **kw)
    if crack:
        sim.set_crack(**crack)
    return sim


def ours(case, seconds, block, repeats=3):
    """Best of ``repeats`` runs (the machine is shared; the best run is the least disturbed)."""
    sim = make(case)
    fs = sim.sample_rate_hz
    sim.step(block)   # compile / load the numba cache, build the discretisation
    n_blocks = max(1, int(round(seconds / repeats * fs / block)))
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n_blocks):
            sim.step(block)
        best = max(best, n_blocks * block / fs / (time.perf_counter() - t0))
    return best


def baseline(case, span_s):
    sim = make(case)
    fs = sim.sample_rate_hz
    n = int(span_s * fs)
    noise = np.random.default_rng(0).standard_normal(n)
    if 'scenario' in CASES[case]:
        sim.step(int(fs))   # 1 s: the rattle builds up from the static start
        # the scenario's own fluctuation: one-sided PSD S0 up to fs/2 = samples of SD sqrt(S0 fs/2)
        u = sim.mean_torque_nm + np.sqrt(sim.torque_psd_nm2_per_hz * fs / 2) * noise
    else:
        sim.step(100)
        u = sim.mean_torque_nm * (1 + 0.2 * noise)
    t0 = time.perf_counter()
    ref, nfev = reference_run(sim, u, method='RK45', rtol=1e-6, atol=1e-12)
    wall = time.perf_counter() - t0
    stats_ref = sim.contact_statistics(ref)
    out = sim.step(n, input_torque_nm=u)[:, 2:]
    err = np.sqrt(np.mean((out - ref) ** 2)) / np.sqrt(np.mean((ref - ref.mean(0)) ** 2))
    return span_s / wall, (sim.contact_statistics(out), stats_ref), err


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=20.0, help='simulated seconds per case')
    ap.add_argument('--block', type=int, default=1000, help='samples per step() call')
    ap.add_argument('--baseline-span', type=float, default=0.1, help='solve_ivp span (s)')
    args = ap.parse_args()
    print(f'gearbox simulator at {FS:.0f} Hz, {args.block}-sample blocks, {args.seconds:g} s '
          f'simulated per case (best of 3 thirds); baseline solve_ivp RK45 over {args.baseline_span:g} s; '
          f'load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores')
    print(f"{'case':<22}{'Hz':>6}{'ours x real time':>18}{'solve_ivp x real time':>23}"
          f"{'ratio':>9}{'rms diff':>10}")
    for case in CASES:
        if case == NEW:
            print('-- new in issue 15 --')
        rt = ours(case, args.seconds, args.block)
        rt_ivp, stats, err = baseline(case, args.baseline_span)
        fs = make(case).sample_rate_hz
        print(f'{case:<22}{fs:>6.0f}{rt:>18.0f}{rt_ivp:>23.2f}{rt / rt_ivp:>9.0f}{err:>10.1e}')
        if case == 'rattle scenario':
            rattle_span = stats
    print('targets: linear >= 1000x real time, backlash >= 100x real time')
    ours_st, ref_st = rattle_span
    print(f'rattle scenario over the {args.baseline_span:g} s span, ours / solve_ivp: gap fraction '
          f"{ours_st['gap_fraction']:.3f} / {ref_st['gap_fraction']:.3f}, back-flank contacts/s "
          f"{ours_st['back_flank_impacts_per_s']:.0f} / {ref_st['back_flank_impacts_per_s']:.0f} "
          '(the impacts make the two trajectories part after ~50 ms - RK45 at rtol 1e-6 is itself '
          '7 % rms off DOP853 at rtol 1e-10 over 0.1 s - so their rms diff is large; the '
          'statistics are what carries over)')
    rattle_figures(args.seconds)


def rattle_figures(seconds):
    """Backlash use in the rattle scenario, against the paper's load with the same backlash."""
    print('backlash b = 0.1 mm, after 1 s of settling, noise-free, 3 seeds:')
    print(f"{'case':<34}{'gap fraction':>14}{'back flank':>12}{'back-flank contacts/s':>24}")
    for label, maker in (('rattle scenario (10 N*m, 20 N^2m^2/Hz)', lambda seed: from_node_parameters(
            dict(load_scenario('rattle').node('gearbox_sim').params, noise_rel=0.0, seed=seed))),
                         ('paper load (100 N*m, 0.16 N^2m^2/Hz)', lambda seed: GearboxSimulator(
                             backlash_enabled=True, seed=seed))):
        stats = []
        for seed in (1, 2, 3):
            sim = maker(seed)
            sim.step(int(sim.sample_rate_hz))
            stats.append(sim.contact_statistics(sim.step(int(seconds / 3 * sim.sample_rate_hz))[:, 2:]))
        mean = {k: np.mean([st[k] for st in stats]) for k in stats[0]}
        print(f"{label:<34}{mean['gap_fraction']:>14.3f}{mean['back_flank_fraction']:>12.3f}"
              f"{mean['back_flank_impacts_per_s']:>24.1f}")


if __name__ == '__main__':
    main()
