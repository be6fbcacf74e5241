"""Benchmark of the gearbox simulator: simulated seconds per wall-clock second at 10 kHz.

Runs, in one process on one core (BLAS threads pinned to 1):
  - the linear model (exact FOH discretisation, compiled diagonal recursion),
  - the backlash model (eq 21, 24; exponential PEC integrator),
  - a localised tooth crack (time-varying mesh stiffness, same integrator),
and, as the baseline, scipy.integrate.solve_ivp (RK45) on the same equations
(gearbox_sim.reference, max_step one sample, rtol 1e-6) over a short span.
Prints real-time factors, their ratio to solve_ivp and the rms difference
between the two solutions. Targets (issue 2): >= 1000x real time linear,
>= 100x backlash.

    .venv/bin/python benchmarks/bench_gearbox.py [--seconds 20] [--block 1000]
"""
import argparse
import os
import time

for _var in ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')   # "on one core"

import numpy as np  # noqa: E402

from gearbox_sim.reference import reference_run  # noqa: E402
from gearbox_sim.simulator import GearboxSimulator  # noqa: E402

FS = 10000.0
CASES = {
    'linear': dict(),
    'backlash': dict(backlash_enabled=True, backlash_mm=0.1),
    'backlash rattle': dict(backlash_enabled=True, backlash_mm=0.1, mean_torque_nm=20.0,
                            torque_psd_nm2_per_hz=0.72),
    'crack (localised)': dict(crack=dict(mesh='sun_planet_1', depth=0.3, onset_s=0.0)),
}


def make(case):
    kw = dict(CASES[case])
    crack = kw.pop('crack', None)
    sim = GearboxSimulator(sample_rate_hz=FS, seed=1, **kw)
    if crack:
        sim.set_crack(**crack)
    return sim


def ours(case, seconds, block, repeats=3):
    """Best of ``repeats`` runs (the machine is shared; the best run is the least disturbed)."""
    sim = make(case)
    sim.step(block)   # compile / load the numba cache, build the discretisation
    n_blocks = max(1, int(round(seconds / repeats * FS / block)))
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n_blocks):
            sim.step(block)
        best = max(best, n_blocks * block / FS / (time.perf_counter() - t0))
    return best


def baseline(case, span_s):
    sim = make(case)
    sim.step(100)
    n = int(span_s * FS)
    u = sim.mean_torque_nm * (1 + 0.2 * np.random.default_rng(0).standard_normal(n))
    t0 = time.perf_counter()
    ref, nfev = reference_run(sim, u, method='RK45', rtol=1e-6, atol=1e-12)
    wall = time.perf_counter() - t0
    out = sim.step(n, input_torque_nm=u)[:, 2:]
    err = np.sqrt(np.mean((out - ref) ** 2)) / np.sqrt(np.mean((ref - ref.mean(0)) ** 2))
    return span_s / wall, nfev, err


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=20.0, help='simulated seconds per case')
    ap.add_argument('--block', type=int, default=1000, help='samples per step() call')
    ap.add_argument('--baseline-span', type=float, default=0.1, help='solve_ivp span (s)')
    args = ap.parse_args()
    print(f'gearbox simulator at {FS:.0f} Hz, {args.block}-sample blocks, {args.seconds:g} s '
          f'simulated per case (best of 3 thirds); baseline solve_ivp RK45 over {args.baseline_span:g} s; '
          f'load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores')
    print(f"{'case':<20}{'ours x real time':>18}{'solve_ivp x real time':>23}{'ratio':>9}"
          f"{'rms diff':>10}")
    for case in CASES:
        rt = ours(case, args.seconds, args.block)
        rt_ivp, _, err = baseline(case, args.baseline_span)
        print(f'{case:<20}{rt:>18.0f}{rt_ivp:>23.2f}{rt / rt_ivp:>9.0f}{err:>10.1e}')
    print('targets: linear >= 1000x real time, backlash >= 100x real time')


if __name__ == '__main__':
    main()
