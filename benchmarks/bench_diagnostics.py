"""Accuracy, detection and speed of the diagnostics core on the gearbox simulator (no ROS).

    .venv/bin/python benchmarks/bench_diagnostics.py            # default run (~5 min on 2 cores)
    .venv/bin/python benchmarks/bench_diagnostics.py --full     # table 3 at 10 % noise too
    .venv/bin/python benchmarks/bench_diagnostics.py --quick    # 6 simulated minutes, fewer rows

Tables printed:
 1. identification on 10 s windows at 5 kHz: frequencies against the model's true
    modes (gearbox_sim true_modes), median |error|, spurious / missed modes, time per
    window; our LSCF (input→response FRF), our SSI-cov (output-only) and, side by side on
    the same windows, pyOMA2's SSI-cov with its automatic clustering ('Kvaale' preset:
    no manual pole picking on either side). pyOMA2 is a benchmark-only dependency
    (pip install pyoma-2==1.4.3: it pulls pandas, scikit-learn and pydantic, so it is not
    in requirements-dev.txt); without it that column is skipped.
 5. pyOMA2's own example data, 60 s windows: ours self-configured (no frequency given)
    beside pyOMA2 SSI-cov given the true frequencies (needs pyOMA2 for the data).
 6. a sweep of damping, noise and sample rate on scipy spring-mass chains (not the
    gearbox): false alarms per hour and the delay to flag a 2 % stiffness loss.
 7. false alarms on short healthy streams (many seeds; output only, one and two measured
    inputs; 20 and 30 s windows, 60 and 120 s streams): alarms per window against the
    design rate, and the coverage of each window's frequency uncertainty (freq_std).
 2. detection: healthy until 30 s, then the fault; level reached, delay after onset,
    final stiffness-ratio estimate, false alarms before the onset.
 3. false alarms over simulated hours of healthy running with noise (faster than real time),
    and the monitor's CPU per second of stream (what each monitor of a fleet costs).
 4. compute per analysed window in the streaming monitor (6 channels at 5 kHz).
 8. (--sequential: this table only, a few minutes) the sequential test on scipy systems:
    after a healthy stream arms it, every stiffness scaled so that the common shift is
    1, 2 and 5 window scatters σ_w (its measured healthy scatter); the delay to flag
    (independent windows of post-change data) against Lorden's bound at the same
    false-alarm ARL, whether the alarm held to the end; the monitor's CPU per stream
    second with the test off and on.
 9. (--systems: this table only, about 20 min; --quick a few) systems built without the
    gearbox simulator (benchmarks/systems.py), three held out and printed apart, fed in
    0.5 s blocks: each true mode tracked within 2 % or accounted for (blind, coverage
    gap), forcing lines taken as modes, false alarms per healthy hour against the
    design rate, the delay to flag 1, 2 and 5 σ_w shifts against Lorden's bound, CPU
    per stream second.
10. (--sensor: this table only; --quick, --workers N) sensor faults on one channel of
    five systems of benchmarks/systems.py (two non-stationary, two held out, printed
    apart), fed as cm_sim analyze feeds a CSV: the fault named % of its windows, time to
    name, windows naming a healthy channel (a healthy encoder channel in coarse codes
    among the faults), windows claiming a stiffness change, true
    modes still tracked; then a real stiffness loss during a sensor fault: flagged after
    how long, the sensor still named.
11. (--cpu: this table only, ~1 min) the CPU per stream second of one default monitor
    on the gearbox stream as a fleet's pair feeds it (0.25 s blocks), over 0-30 s (it
    learns its baseline) and 60-120 s (steady), and of each of its stages.
Every figure is measured in this run; targets are checked at the end.
"""
import argparse
import collections
import logging
import os
import sys
import time
import warnings

# Same setting as the node (diagnostics/node.py): single-threaded BLAS for small matrices.
# It applies to pyOMA2 in this process as well, so the comparison stays like for like.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402

from diagnostics.detector import ERROR, NAMES, OK, WARN
from diagnostics.monitor import ModalMonitor, MonitorConfig
from gearbox_sim.model import GearboxParams, modal_analysis
from gearbox_sim.simulator import GearboxSimulator
from monitor_stages import CPU_STAGES, time_stages

FS = 5000.0
STREAM = {}    # MonitorConfig settings of every streaming monitor (--hop-s, --steady-hops)
BAND = (50.0, 400.0)


def planet_factors(n, value=0.5):
    """Mesh factors with planet 1's sun and ring meshes at ``value`` (order of mesh_names)."""
    f = np.ones(2 * n)
    f[0] = f[n] = value
    return f


def stream_config(with_hop=False, **settings):
    """MonitorConfig of a streaming monitor: ``settings`` and the command line's
    --steady-hops (tables 2-4, 6, 7) and, ``with_hop``, --hop-s (the gearbox's tables 2-4)."""
    extra = {k: v for k, v in STREAM.items() if with_hop or k != 'hop_s'}
    return MonitorConfig(**{**settings, **extra})


def _stream_label():
    """The command line's stream settings for a table title ('' when defaults)."""
    parts = ([f"hop {STREAM['hop_s']:g} s"] if 'hop_s' in STREAM else []) + \
        ([f"long window every {STREAM['steady_hops']} hop(s) when steady"]
         if 'steady_hops' in STREAM else [])
    return ''.join(', ' + x for x in parts)


def make_sim(n, noise, seed, factor=1.0, mesh=None):
    sim = GearboxSimulator(GearboxParams(n_planets=n), FS, seed=seed, noise_rel=noise)
    if mesh is not None:
        sim.set_mesh_factors(mesh)
    sim.set_stiffness_factor(factor)
    return sim


def visible_true_modes(sim):
    """True flexible frequencies and which of them the sun torque excites (|φ_sun| > 0)."""
    freq, factors, _ = sim.true_modes()
    modes = modal_analysis(sim.params, factors)
    phi = modes.shapes[:, modes.flexible]
    sun = np.abs(phi[0]) / np.max(np.abs(phi[0]))
    return freq, sun > 1e-3


def score(found_hz, true_hz, visible):
    """Relative errors of identified modes against the nearest visible true mode;
    spurious = found farther than 2 % from any; missed = visible modes with none near."""
    tv = true_hz[visible]
    errs, spurious = [], 0
    for f in found_hz:
        e = np.min(np.abs(tv - f) / tv)
        if e > 0.02:
            spurious += 1
        else:
            errs.append(e)
    missed = sum(1 for t in tv if not any(abs(f - t) / t <= 0.02 for f in found_hz))
    return errs, spurious, missed


# --------------------------------------------------------------------- pyOMA2 (optional)
def pyoma_available():
    try:
        import pyoma2  # noqa: F401
        return True
    except ImportError:
        return False


def pyoma_ssi_cov(y, fs):
    """pyOMA2 SSI-cov on the response channels, decimated by 4 (~1.25 kHz; ours now sees
    the whole band to 0.4 fs undecimated), the block rows ours derives and orders (≤ 40,
    step 2), automatic clustering 'Kvaale' in 50-400 Hz."""
    from pyoma2.algorithms import SSI
    from pyoma2.algorithms.data.run_params import Clustering
    from pyoma2.setup import SingleSetup
    from scipy.signal import decimate
    yd = decimate(y, 4, axis=0)
    ss = SingleSetup(yd, fs=fs / 4)
    rows = ModalMonitor(y.shape[1], False, MonitorConfig(sample_rate_hz=fs)).cfg.ssi_block_rows
    alg = SSI(name='cov', method='cov', br=rows, ordmax=40, step=2)
    ss.add_algorithms(alg)
    ss.run_by_name('cov')
    alg.add_clustering(Clustering(name='auto', quick='Kvaale', freqlim=BAND))
    alg.run_clustering('auto')
    return np.asarray(alg.result.clustering_results['auto'].Fn, float)


# --------------------------------------------------------------------- table 1
def ours(block, n_resp, method):
    """Our identification of one raw 10 s window, cold: the monitor's own accumulator and
    identification (every segment's FFT included in the time, nothing carried over)."""
    mon = ModalMonitor(n_resp, method == 'frf',
                       MonitorConfig(method=method, window_s=len(block) / FS))
    data = block if method == 'frf' else block[:, 1:]
    mon.acc.add(data)
    return mon._identify(mon.acc.spectra(0))


def table_identification(scenarios, n_windows, with_pyoma):
    hdr = (f"{'scenario':<26}{'true modes (Hz)':<34}{'LSCF found':<26}"
           f"{'LSCF err':>9}{'SSI err':>9}{'pyOMA2':>9}  {'spur/miss L,S,P':<16}"
           f"{'LSCF ms':>8}{'SSI ms':>8}{'pyOMA ms':>9}{'x faster':>9}")
    print('\n1. Identification, 10 s windows at 5 kHz (median |error| of identified modes, %)')
    print(hdr)
    print('-' * len(hdr))
    rows = []
    for name, n, noise, factor, mesh in scenarios:
        sim = make_sim(n, noise, seed=10 + n, factor=factor, mesh=mesh)
        true_hz, vis = visible_true_modes(sim)
        sim.step(int(2 * FS))                    # let the start transient decay
        acc = {'frf': [], 'ssi': [], 'pyoma': []}
        bad = {'frf': [0, 0], 'ssi': [0, 0], 'pyoma': [0, 0]}
        times = {'frf': [], 'ssi': [], 'pyoma': []}
        found_l = []
        for _ in range(n_windows):
            b = sim.step(int(10 * FS))[:, 1:]
            for m in ('frf', 'ssi'):
                t0 = time.perf_counter()
                modes = ours(b, n + 2, m)
                times[m].append(time.perf_counter() - t0)
                f = [x.freq_hz for x in modes]
                if m == 'frf':
                    found_l.append(f)
                e, s, mi = score(f, true_hz, vis)
                acc[m] += e
                bad[m][0] += s
                bad[m][1] += mi
            if with_pyoma:
                t0 = time.perf_counter()
                f = pyoma_ssi_cov(b[:, 1:], FS)
                times['pyoma'].append(time.perf_counter() - t0)
                e, s, mi = score(f, true_hz, vis)
                acc['pyoma'] += e
                bad['pyoma'][0] += s
                bad['pyoma'][1] += mi
        med = {k: (100 * float(np.median(v)) if v else float('nan')) for k, v in acc.items()}
        ms = {k: (1e3 * float(np.median(v)) if v else float('nan')) for k, v in times.items()}
        shown_true = ' '.join(f'{f:.1f}' + ('' if v else '*') for f, v in zip(true_hz, vis))
        shown_found = ' '.join(f'{f:.2f}' for f in found_l[-1])
        sm = ','.join(f'{bad[k][0]}/{bad[k][1]}' for k in ('frf', 'ssi', 'pyoma'))
        ratio = ms['pyoma'] / ms['ssi'] if with_pyoma else float('nan')
        print(f"{name:<26}{shown_true:<34}{shown_found:<26}{med['frf']:>9.4f}{med['ssi']:>9.4f}"
              f"{med['pyoma']:>9.4f}  {sm:<16}{ms['frf']:>8.1f}{ms['ssi']:>8.1f}"
              f"{ms['pyoma']:>9.1f}{ratio:>9.1f}")
        rows.append(dict(name=name, n=n, noise=noise, med=med, ms=ms, bad=bad, ratio=ratio))
    print('(* = planet mode with sun and carrier at rest: not excited by the sun torque, '
          'invisible by design; errors are over the identified modes; spur/miss per method '
          'summed over windows)')
    return rows


# --------------------------------------------------------------------- table 2
def run_stream(sim, mon, t_end_s, onset_s=None, apply=None, block=100, on_result=None,
               cpu=None):
    """Feed the simulator's blocks to the monitor until t_end_s; apply() at onset_s.
    ``cpu`` (a list), if given, receives the monitor's CPU seconds (this thread, in add)."""
    results = []
    spent = 0.0
    applied = onset_s is None
    while sim.sim_time_s < t_end_s - 1e-9:
        if not applied and sim.sim_time_s >= onset_s - 1e-9:
            apply(sim)
            applied = True
        b = sim.step(block)
        t0 = time.thread_time()
        out = mon.add(b[:, 1:], b[0, 0])
        spent += time.thread_time() - t0
        for r in out:
            if on_result is not None:
                on_result(r)
            else:
                results.append(r)
    if cpu is not None:
        cpu.append(spent)
    return results


def table_detection(cases):
    print('\n2. Detection (default monitor: 10 s window, 2.5 s short window'
          + ('' if 'hop_s' in STREAM else ', hop ~0.8 s') + _stream_label()
          + '; WARN |shift| >= 0.5 %, ERROR >= 5 %); onset at 30 s')
    hdr = (f"{'scenario':<28}{'expect':<8}{'reached':<9}{'WARN after':>11}{'ERROR after':>12}"
           f"{'k ratio est':>12}{'true':>7}{'new mode (Hz)':>15}{'false alarms':>14}")
    print(hdr)
    print('-' * len(hdr))
    rows = []
    onset = 30.0
    for name, n, noise, factor, mesh, expect in cases:
        sim = make_sim(n, noise, seed=20 + n)
        mon = ModalMonitor(n + 2, True, stream_config(with_hop=True))

        def apply(s, factor=factor, mesh=mesh):
            if mesh is not None:
                s.set_mesh_factors(mesh)
            s.set_stiffness_factor(factor)
        res = run_stream(sim, mon, 60.0, onset, apply)
        pre = [r for r in res if r.t_end_s < onset]
        post = [r for r in res if r.t_end_s >= onset]
        false = sum(1 for r in pre if r.level != OK)
        first = {lv: next((r.t_end_s - onset for r in post if r.level >= lv), None)
                 for lv in (WARN, ERROR)}
        reached = max((r.level for r in post[-5:]), default=OK)
        k_est = post[-1].report.stiffness_ratio_estimate()
        new = [t.freq_hz for t in post[-1].report.new_modes]
        fmt = (lambda v: f'{v:.2f} s' if v is not None else '-')
        print(f"{name:<28}{NAMES[expect]:<8}{NAMES[reached]:<9}{fmt(first[WARN]):>11}"
              f"{fmt(first[ERROR]):>12}{k_est:>12.4f}{factor if mesh is None else float('nan'):>7.2f}"
              f"{(' '.join(f'{f:.1f}' for f in new) or '-'):>15}{false:>14}")
        rows.append(dict(name=name, factor=factor, mesh=mesh, expect=expect, reached=reached,
                         first=first, false=false, k=k_est))
    return rows


# --------------------------------------------------------------------- tables 3, 4
def table_false_alarms(hours, noises):
    print(f'\n3. False alarms, healthy, N = 3, {hours:g} simulated hour(s) per noise level'
          + _stream_label())
    hdr = (f"{'noise':<8}{'windows':>9}{'non-OK windows':>16}{'level changes':>15}"
           f"{'max |shift| %':>15}{'wall s':>8}{'x real time':>12}{'monitor CPU ms/s':>18}")
    print(hdr)
    print('-' * len(hdr))
    rows, computes = [], []
    for noise in noises:
        sim = make_sim(3, noise, seed=30)
        mon = ModalMonitor(5, True, stream_config(with_hop=True))
        stats = dict(n=0, bad=0, worst=0.0)

        def seen(r):
            computes.append((r.compute_s, r.cpu_s))
            if not r.report.baseline_ready:
                return
            stats['n'] += 1
            stats['bad'] += r.level != OK
            stats['worst'] = max(stats['worst'], r.severity)
        t0, cpu = time.perf_counter(), []
        run_stream(sim, mon, hours * 3600.0, block=500, on_result=seen, cpu=cpu)
        wall = time.perf_counter() - t0
        # the monitor's CPU per second of stream: what a fleet of monitors pays
        ms_per_s = 1e3 * cpu[0] / (hours * 3600.0)
        print(f"{100 * noise:<7.0f}%{stats['n']:>9}{stats['bad']:>16}{mon.detector.transitions:>15}"
              f"{stats['worst']:>15.3f}{wall:>8.1f}{hours * 3600 / wall:>12.0f}{ms_per_s:>18.2f}")
        rows.append(dict(noise=noise, **stats, transitions=mon.detector.transitions,
                         monitor_ms_per_s=ms_per_s))
    return rows, np.array(computes)


def print_compute(computes):
    print('\n4. Compute per analysed window in the streaming monitor (input + 5 responses at 5 kHz;'
          ' long and short window identified, LSCF)')
    ms, cpu = 1e3 * computes[:, 0], 1e3 * computes[:, 1]
    print(f'   windows {len(ms)}: CPU median {np.median(cpu):.2f} ms, p95 '
          f'{np.percentile(cpu, 95):.2f} ms; wall median {np.median(ms):.2f} ms, p95 '
          f'{np.percentile(ms, 95):.2f} ms, max {np.max(ms):.1f} ms (wall time includes the '
          f'shared machine\'s scheduling; load average {os.getloadavg()[0]:.1f} on '
          f'{os.cpu_count()} CPUs)')
    return float(np.median(cpu))


# --------------------------------------------------------------------- tables 5, 6
def _match(found_f, found_z, true_f, tol=0.03):
    """Per true mode: (freq error, damping) of the nearest found mode within ``tol``, or None."""
    out = []
    f = np.asarray(found_f)
    for ft in true_f:
        if len(f) and np.min(np.abs(f - ft)) / ft <= tol:
            k = int(np.argmin(np.abs(f - ft)))
            out.append((abs(f[k] - ft) / ft, found_z[k]))
        else:
            out.append(None)
    return out


def _match_unique(found_f, found_z, true_f, tol=0.03):
    """As _match, but each found mode matches one true mode at most (assignment on the
    relative error): two close true modes need two found ones."""
    from scipy.optimize import linear_sum_assignment
    out = [None] * len(true_f)
    if not len(found_f):
        return out
    err = np.abs(np.subtract.outer(np.asarray(true_f), np.asarray(found_f))) \
        / np.asarray(true_f)[:, None]
    cost = np.where(err <= tol, err, 1e3)
    for t, k in zip(*linear_sum_assignment(cost)):
        if err[t, k] <= tol:
            out[t] = (err[t, k], found_z[k])
    return out


def pyoma_example_ssi(y, fs, true_hz):
    """pyOMA2 SSI-cov (br 50, orders <= 80) on one window, modes extracted at the true
    frequencies (its MPE with sel_freq: frequencies given by hand, as its users do)."""
    from pyoma2.algorithms import SSI
    from pyoma2.setup import SingleSetup
    ss = SingleSetup(y, fs=fs)
    alg = SSI(name='cov', method='cov', br=50, ordmax=80, step=2)
    ss.add_algorithms(alg)
    ss.run_by_name('cov')
    ss.mpe('cov', sel_freq=list(true_hz), order_in='find_min')
    return np.asarray(alg.result.Fn, float), np.asarray(alg.result.Xi, float)


def table_pyoma_example(with_pyoma):
    """pyOMA2's own example (5-DOF shear building, 100 Hz, acceleration, zeta 2 %, 10 %
    noise): ours self-configured on the 300 s stream in 60 s windows (no frequency given)
    beside pyOMA2 SSI-cov on the five disjoint 60 s windows (true frequencies given)."""
    print('\n5. pyOMA2 example data (gen.example_data(): 5-DOF, 100 Hz, zeta 2 %, 10 % noise), '
          '60 s windows, healthy throughout')
    try:
        import pyoma2.functions.gen as gen
    except ImportError:
        print('   skipped: pyOMA2 not installed (its example data comes with it)')
        return None
    y, _, (true_hz, zeta, _) = gen.example_data()
    fs = 100.0
    # a fit at every hop (steady_hops 1): this table judges each window's identification
    mon = ModalMonitor(y.shape[1], False, MonitorConfig(sample_rate_hz=fs, window_s=60.0,
                                                        steady_hops=1))
    res = mon.add(y, 0.0)
    rows = {}
    m = [_match([x.freq_hz for x in r.modes], [x.damping_ratio for x in r.modes], true_hz)
         for r in res]
    rows['ours'] = dict(
        windows=len(res), all5=sum(all(x is not None for x in w) for w in m),
        found=np.mean([sum(x is not None for x in w) for w in m]),
        ferr=100 * np.median([x[0] for w in m for x in w if x]),
        zerr=100 * np.median([abs(x[1] - zeta) / zeta for w in m for x in w if x]),
        non_ok=sum(r.level != OK for r in res),
        ms=1e3 * np.median([r.compute_s for r in res]))
    if with_pyoma:
        mp, times = [], []
        n = int(60 * fs)
        for k in range(0, len(y) - n + 1, n):
            t0 = time.perf_counter()
            f, z = pyoma_example_ssi(y[k:k + n], fs, true_hz)
            times.append(time.perf_counter() - t0)
            mp.append(_match(f, z, true_hz))
        rows['pyOMA2'] = dict(
            windows=len(mp), all5=sum(all(x is not None for x in w) for w in mp),
            found=np.mean([sum(x is not None for x in w) for w in mp]),
            ferr=100 * np.median([x[0] for w in mp for x in w if x]),
            zerr=100 * np.median([abs(x[1] - zeta) / zeta for w in mp for x in w if x]),
            non_ok=float('nan'), ms=1e3 * np.median(times))
    print(f"   ours: {mon.cfg.summary()}")
    hdr = (f"   {'method':<34}{'windows':>8}{'all 5 found':>12}{'mean found':>11}"
           f"{'med f err %':>12}{'med zeta err %':>15}{'non-OK':>8}{'ms/window':>10}")
    print(hdr)
    print('   ' + '-' * (len(hdr) - 3))
    names = {'ours': 'ours (self-configured, automatic)',
             'pyOMA2': 'pyOMA2 SSI-cov (true f given)'}
    for k, r in rows.items():
        print(f"   {names[k]:<34}{r['windows']:>8}{r['all5']:>8}/{r['windows']:<3}"
              f"{r['found']:>11.2f}{r['ferr']:>12.3f}{r['zerr']:>15.1f}{r['non_ok']:>8.0f}"
              f"{r['ms']:>10.1f}")
    if not with_pyoma:
        print('   pyOMA2 column skipped (--no-pyoma)')
    print('   (ours: every streaming window, hop 6 s; pyOMA2: the 5 disjoint windows; '
          'a mode counts as found within 3 % of its true frequency)')
    return rows


def chain_modal(n, fs, zeta, k_n_m, stiffness_factor=1.0):
    """Fixed-free spring-mass chain (unit masses, springs k, all x stiffness_factor) from
    scipy.linalg.eigh: natural frequencies (Hz) and mass-normalised shapes."""
    from systems import chain_stiffness, modes_of
    return modes_of(np.eye(n), chain_stiffness(np.full(n, k_n_m * stiffness_factor)))


def chain_response(fs, duration_s, zeta, k_n_m, noise_rel, seed, stiffness_factor=1.0):
    """Displacements under white forces on every mass: modal superposition, each mode
    discretised exactly (zero-order hold, scipy.signal.cont2discrete) and run with lfilter."""
    from scipy.signal import cont2discrete, lfilter
    f_hz, phi = chain_modal(3, fs, zeta, k_n_m, stiffness_factor)
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(int(duration_s * fs), 3))
    y = np.zeros_like(u)
    for r, f in enumerate(f_hz):
        w = 2 * np.pi * f
        num, den, _ = cont2discrete(([1.0], [1.0, 2 * zeta * w, w * w]), 1 / fs, method='zoh')
        q = lfilter(np.ravel(num), den, u @ phi[:, r])
        y += np.outer(q, phi[:, r])
    y += noise_rel * y.std(axis=0) * rng.normal(size=y.shape)
    return y, f_hz


def modal_stream(fs, duration_s, f_hz, zeta, shapes, noise_rel, seed):
    """Responses (n, channels) of modes ``f_hz`` (damping ``zeta``, shapes (channels,
    modes)) each driven by its own white modal force: modal superposition, each mode
    discretised exactly (zero-order hold) and run with lfilter."""
    from scipy.signal import cont2discrete, lfilter
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(int(duration_s * fs), len(f_hz)))
    y = np.zeros((len(u), shapes.shape[0]))
    for r, f in enumerate(f_hz):
        w = 2 * np.pi * f
        num, den, _ = cont2discrete(([1.0], [1.0, 2 * zeta * w, w * w]), 1 / fs, method='zoh')
        # unit peak response per mode: every mode seen above the sensor noise
        y += np.outer(lfilter(np.ravel(num), den, u[:, r]) * 2 * zeta * w * w, shapes[:, r])
    y += noise_rel * y.std(axis=0) * rng.normal(size=y.shape)
    return y


def _sweep_systems(zeta, noise, fs, kind):
    """(healthy stream, stream after all stiffness x0.98, true Hz) for one sweep row."""
    def chain(duration_s, seed, factor):
        k = (0.025 * fs * 2 * np.pi / 0.445) ** 2       # modes at 2.5 %, 7 %, 10 % of fs
        return chain_response(fs, duration_s, zeta, k, noise, seed, stiffness_factor=factor)
    if kind == 'chain':
        return chain, chain_modal(3, fs, zeta, (0.025 * fs * 2 * np.pi / 0.445) ** 2)[0]
    rel = {'close 2 %': [0.025, 0.07, 0.0714],          # two modes 2 % apart
           'pair 0.1 %': [0.025, 0.07, 0.07007],        # a near-repeated pair
           '20 channels': [0.02, 0.045, 0.07, 0.1, 0.14]}[kind]
    n_ch = 20 if kind == '20 channels' else 6
    shapes = np.random.default_rng(7).normal(size=(n_ch, len(rel)))
    f_hz = np.array(rel) * fs

    def modal(duration_s, seed, factor):
        return modal_stream(fs, duration_s, f_hz * np.sqrt(factor), zeta, shapes, noise,
                            seed), f_hz * np.sqrt(factor)
    return modal, f_hz


def table_sweep(healthy_s, window_s):
    """False alarms and the delay to flag a 2 % stiffness loss (all stiffness x0.98,
    modes -1 %), output-only, self-configured: 3-mass chains (modes at 2.5 %, 7 %, 10 %
    of fs), one factor varied at a time around zeta 2 %, noise 10 %, 1 kHz; then zeta
    0.2 %, two modes 2 % apart, a near-repeated pair (0.1 % apart) and 5 modes on 20
    channels (random shapes, scipy modal superposition). Per row also the modes found
    per window against those expected and the median frequency / damping error."""
    print(f'\n6. Sweep on scipy systems (output-only SSI, self-configured, '
          f'{window_s:g} s windows): {healthy_s / 60:g} healthy minutes, then all stiffness x0.98')
    cases = [(0.02, 0.10, 1000.0, 'chain'), (0.005, 0.10, 1000.0, 'chain'),
             (0.05, 0.10, 1000.0, 'chain'), (0.02, 0.01, 1000.0, 'chain'),
             (0.02, 0.30, 1000.0, 'chain'), (0.02, 0.10, 100.0, 'chain'),
             (0.02, 0.10, 10000.0, 'chain'), (0.002, 0.10, 1000.0, 'chain'),
             (0.02, 0.10, 1000.0, 'close 2 %'), (0.02, 0.10, 1000.0, 'pair 0.1 %'),
             (0.02, 0.10, 1000.0, '20 channels')]
    hdr = (f"   {'system':<12}{'zeta %':>7}{'noise %':>8}{'fs Hz':>7}{'modes Hz':>30}"
           f"{'found':>10}{'f err %':>8}{'z err %':>8}{'windows':>8}{'non-OK':>7}"
           f"{'false/h':>8}{'flag 2 %':>12}{'ms/win':>7}")
    print(hdr)
    print('   ' + '-' * (len(hdr) - 3))
    rows = []
    for zeta, noise, fs, kind in cases:
        make, f_hz = _sweep_systems(zeta, noise, fs, kind)
        y, _ = make(healthy_s, 40, 1.0)
        y2, _ = make(90.0, 41, 0.98)
        mon = ModalMonitor(y.shape[1], False, stream_config(sample_rate_hz=fs, window_s=window_s))
        res = mon.add(y, 0.0)
        ready = [r for r in res if r.report.baseline_ready]
        non_ok = sum(r.level != OK for r in ready)
        starts = sum(1 for a, b in zip([None] + ready[:-1], ready)
                     if b.level != OK and (a is None or a.level == OK))
        after = mon.add(y2, healthy_s)
        flag = next((r.t_end_s - healthy_s for r in after
                     if r.level >= WARN and r.blind is None), None)
        ms = 1e3 * np.median([r.compute_s for r in res])
        per_h = starts * 3600.0 / max(1e-9, (ready[-1].t_end_s - ready[0].t_end_s)) \
            if len(ready) > 1 else float('nan')
        found, ferr, zerr = [], [], []
        for r in res:
            # a repeated root (multiplicity 2) stands for both modes of the pair
            fz = [(m.freq_hz, m.damping_ratio) for m in r.modes for _ in range(m.multiplicity)]
            got = _match_unique([x[0] for x in fz], [x[1] for x in fz], f_hz)
            found.append(sum(g is not None for g in got))
            ferr += [100 * g[0] for g in got if g is not None]
            zerr += [100 * abs(g[1] - zeta) / zeta for g in got if g is not None]
        shown = ' '.join(f'{f:.4g}' for f in f_hz)
        print(f"   {kind:<12}{100 * zeta:>7.1f}{100 * noise:>8.0f}{fs:>7.0f}{shown:>30}"
              f"{np.median(found):>6.0f}/{len(f_hz):<3}{np.median(ferr) if ferr else np.nan:>8.3f}"
              f"{np.median(zerr) if zerr else np.nan:>8.1f}{len(ready):>8}{non_ok:>7}{per_h:>8.1f}"
              f"{(f'{flag:.1f} s' if flag is not None else 'not in 90 s'):>12}{ms:>7.1f}")
        rows.append(dict(zeta=zeta, noise=noise, fs=fs, kind=kind, non_ok=non_ok, per_h=per_h,
                         flag=flag, found=float(np.median(found)), expected=len(f_hz)))
    print('   (found: median modes per window within 3 % of a true one (a repeated root counts '
          'twice); false/h: alarms started per hour of healthy data after the baseline; flag: '
          'first non-blind WARN/ERROR after the change, stream time)')
    return rows


# --------------------------------------------------------------------- table 7
def chain_io_response(fs, duration_s, zeta, k_n_m, noise_rel, seed, force_at=None):
    """The 3-mass chain of table 6 under white forces at the masses ``force_at`` (None:
    every mass, nothing measured): returns (measured forces (n, n_in), displacements
    (n, 3), natural frequencies Hz). Modal superposition, each mode discretised exactly
    (zero-order hold), as chain_response."""
    from scipy.signal import cont2discrete, lfilter
    f_hz, phi = chain_modal(3, fs, zeta, k_n_m)
    rng = np.random.default_rng(seed)
    at = list(range(3)) if force_at is None else list(force_at)
    u = rng.normal(size=(int(duration_s * fs), len(at)))
    y = np.zeros((len(u), 3))
    for r, f in enumerate(f_hz):
        w = 2 * np.pi * f
        num, den, _ = cont2discrete(([1.0], [1.0, 2 * zeta * w, w * w]), 1 / fs, method='zoh')
        q = lfilter(np.ravel(num), den, u @ phi[at, r])
        y += np.outer(q, phi[:, r])
    y += noise_rel * y.std(axis=0) * rng.normal(size=y.shape)
    return (u[:, :0] if force_at is None else u), y, f_hz


def healthy_short_streams(kinds, seeds, windows_s, durations_s, fs=1000.0, zeta=0.02,
                          noise_rel=0.05):
    """False alarms on short healthy streams: for each kind ('output only', '1 input',
    '2 inputs': forces at masses 0 / 0 and 2 measured) and window length, ``seeds``
    independent streams (3-mass chain, modes at 1.4 %, 4 %, 5.7 % of fs, zeta 2 %),
    self-configured. A stream of d seconds is the first d seconds of the longest (the
    monitor is causal), so each duration's row counts the windows ending by d. Per row:
    windows judged (baseline learnt), alarms (OK -> WARN/ERROR transitions), the windows
    whose shift passed a test (beyond the WARN percentage, before persistence), the
    spread of the healthy windows' z-scores of the shift test (shift / its std,
    TrackedMode.shift_std_hz), the alarms' numbers (alarm_detail) and the coverage of
    freq_std: the std of (f - mean over the seeds) / freq_std, the same window and mode
    across the seeds (independent streams; ~1 if freq_std is the real scatter)."""
    force = {'output only': None, '1 input': [0], '2 inputs': [0, 2]}
    rows = {(k, W, d): dict(kind=k, window_s=W, duration_s=d, seeds=len(seeds), windows=0,
                            alarms=0, exceed=0, z=[], est={}, s=0.0, details=[])
            for k in kinds for W in windows_s for d in durations_s}
    for kind in kinds:
        for W in windows_s:
            for seed in seeds:
                t0 = time.perf_counter()
                u, y, f_hz = chain_io_response(fs, max(durations_s), zeta,
                                               4e4 * (fs / 1000.0) ** 2, noise_rel, seed,
                                               force[kind])
                mon = ModalMonitor(3, u.shape[1], stream_config(sample_rate_hz=fs, window_s=W))
                res = mon.add(np.column_stack([u, y]), 0.0)
                spent = time.perf_counter() - t0
                for d in durations_s:
                    row = rows[(kind, W, d)]
                    row['s'] += spent
                    # Hann resolution bandwidth over the lowest mode's half-power bandwidth
                    # (FRF only; > 1: the window cannot resolve that mode)
                    row['resolution'] = (1.5 * fs / mon.cfg.nperseg / (2 * zeta * f_hz[0])
                                         if u.shape[1] else float('nan'))
                    part = [r for r in res if r.t_end_s <= d + 1e-9]
                    ready = [r for r in part if r.report.baseline_ready]
                    row['windows'] += len(ready)
                    started = [b for a, b in zip([None] + ready[:-1], ready)
                               if b.level != OK and (a is None or a.level == OK)]
                    row['alarms'] += len(started)
                    # windows whose shift passed a test before persistence (the design rate)
                    row['exceed'] += sum(r.severity >= mon.cfg.warn_shift_percent for r in ready)
                    row['details'] += [(seed, alarm_detail(r, mon.cfg)) for r in started]
                    for r in ready:
                        for m in r.report.modes:
                            if not m.is_new and not m.missed and np.isfinite(m.freq_hz):
                                sd = m.shift_std_hz(mon.cfg.shift_floor_percent)
                                row['z'].append((m.freq_hz - m.baseline_hz) / sd)
                    for r in part:
                        for m in r.modes:
                            j = int(np.argmin(np.abs(f_hz - m.freq_hz)))
                            if abs(m.freq_hz - f_hz[j]) < 0.03 * f_hz[j]:
                                row['est'].setdefault((r.index, j), []).append(
                                    (m.freq_hz, m.freq_std_hz))
    out = []
    for row in rows.values():
        cover = []
        for v in row.pop('est').values():
            if len(v) >= 5:
                v = np.array(v)
                cover += list((v[:, 0] - v[:, 0].mean()) / v[:, 1]
                              * np.sqrt(len(v) / (len(v) - 1)))
        z = row.pop('z')
        row['z_std'] = float(np.std(z)) if z else float('nan')
        row['coverage'] = float(np.std(cover)) if cover else float('nan')
        out.append(row)
    return out


def alarm_detail(r, cfg):
    """One line per test of the window ``r`` that raised an alarm: the common shift's z
    (shift / its std) against its critical value, then per baseline mode seen: z and
    critical value (t quantile at alpha / modes), the baseline scatter s_b, its windows n
    and independent windows n_eff, the window's sigma_w and the fitted half-power
    bandwidth over the Hann resolution bandwidth B_e = 1.5 fs / nperseg."""
    from diagnostics.tracking import t_quantile
    fl = cfg.shift_floor_percent
    s, sd = r.common_shift
    lines = [f't {r.t_end_s:6.1f} s  common {s:+.3f} % z {s / sd:+.2f} (critical '
             f'{t_quantile(cfg.significance_alpha, r.common_dof):.2f}, nu {r.common_dof:.3g})']
    seen = [m for m in r.report.modes if not m.is_new and not m.missed and np.isfinite(m.freq_hz)]
    b_e = 1.5 * cfg.sample_rate_hz / cfg.nperseg
    for m in seen:
        u = m.shift_std_hz(fl)
        crit = m.significance_threshold_hz(cfg.significance_alpha / len(seen), fl) / u
        lines.append(f'    {m.baseline_hz:8.3f} Hz shift {m.shift_percent:+.2f} % z '
                     f'{(m.freq_hz - m.baseline_hz) / u:+.2f} (critical {crit:.2f}) s_b '
                     f'{m.baseline_std_hz:.4f} n {m.baseline_n} n_eff {m.baseline_n_eff:.2f} '
                     f'sigma_w {m.freq_std_hz:.4f} B_fit/B_e '
                     f'{2 * m.damping_ratio * m.freq_hz / b_e:.2f}')
    return lines


DESIGN_RATE_PER_WINDOW = 2e-3      # README "Diagnostics": two z-tests at alpha 1e-3


def table_short_streams(n_seeds, durations_s=(60.0, 120.0), windows_s=(20.0, 30.0),
                        show_alarms=False):
    """Table 7: false alarms on short healthy streams (the harness above); with
    ``show_alarms`` the numbers of every alarm's tests (alarm_detail)."""
    print(f'\n7. False alarms on short healthy streams: 3-mass scipy chains at 1 kHz (modes '
          f'14/40/57 Hz, zeta 2 %, 5 % noise), {n_seeds} seeds per row, self-configured')
    hdr = (f"   {'kind':<13}{'window s':>9}{'stream s':>9}{'windows':>9}{'alarms':>8}"
           f"{'per window':>12}{'tests hit':>10}{'design':>9}{'z std':>7}{'freq_std cover':>15}"
           f"{'B_e/B':>7}"
           f"{'s':>6}")
    print(hdr)
    print('   ' + '-' * (len(hdr) - 3))
    rows = healthy_short_streams(['output only', '1 input', '2 inputs'], range(n_seeds),
                                 windows_s, durations_s)
    for r in rows:
        rate = r['alarms'] / max(1, r['windows'])
        r['rate'] = rate
        print(f"   {r['kind']:<13}{r['window_s']:>9g}{r['duration_s']:>9g}{r['windows']:>9}"
              f"{r['alarms']:>8}{rate:>12.1e}{r['exceed'] / max(1, r['windows']):>10.1e}"
              f"{DESIGN_RATE_PER_WINDOW:>9.0e}{r['z_std']:>7.2f}"
              f"{r['coverage']:>15.2f}{r['resolution']:>7.2f}{r['s']:>6.0f}")
    if show_alarms:
        for r in rows:
            if r['duration_s'] != max(durations_s):
                continue              # the shorter streams' alarms are among these
            for seed, lines in r['details']:
                print(f"   alarm: {r['kind']}, {r['window_s']:g} s windows, seed {seed}, "
                      + '\n   '.join(lines))
    print('   (s: seconds spent on the streams, each shorter row a prefix of the longest)')
    print('   (alarms: OK -> WARN/ERROR transitions after the baseline; tests hit: windows '
          'whose shift passed a test, beyond the WARN percentage, before persistence, per '
          'window; z std: spread of the '
          'healthy shift / its std; freq_std cover: std of (f - mean over the '
          'seeds) / freq_std per window and mode, ~1 when freq_std is the real scatter; B_e/B: '
          'Hann resolution bandwidth over the 14 Hz mode\'s half-power bandwidth, FRF only: '
          'above 1 the window cannot resolve it)')
    return rows


# --------------------------------------------------------------------- table 8
def _sequential_systems():
    """(name, n_channels, stream(duration_s, seed, stiffness_factor), fs): scipy systems
    independent of the gearbox (chain_response, modal_stream)."""
    fs = 200.0
    shapes = np.array([[1.0, 0.6], [0.5, -1.0]])

    def chain(duration_s, seed, factor):
        return chain_response(fs, duration_s, 0.01, 1e4, 0.05, seed, stiffness_factor=factor)[0]

    def two(duration_s, seed, factor):
        return modal_stream(fs, duration_s, np.array([12.0, 31.0]) * np.sqrt(factor), 0.015,
                            shapes, 0.05, seed)
    return [('3-mass chain 7-29 Hz, zeta 1 %, SSI', 3, chain, fs),
            ('2 modes 12/31 Hz, zeta 1.5 %, SSI', 2, two, fs)]


def _feed(mon, y, t0, fs, cpu=None):
    out = []
    c0 = time.thread_time()
    for i in range(0, len(y), 100):
        out += mon.add(y[i:i + 100], t0 + i / fs)
    if cpu is not None:
        cpu.append(time.thread_time() - c0)
    return out


def table_sequential(shifts_sigma=(1.0, 2.0, 5.0), cpu_s=120.0):
    """Table 8 (module docstring). Returns rows: name, shift, delay (windows or None),
    ideal, held."""
    import copy

    from diagnostics.sequential import (ARM_WINDOWS, FALSE_ALARM_WINDOWS, QUARANTINE_WINDOWS,
                                        ideal_delay_windows)
    print('\nTable 8: sequential test (CUSUM) on scipy systems, default 10 s windows; '
          f'false-alarm ARL {FALSE_ALARM_WINDOWS:g} independent windows')
    print(f"{'system':<38} {'shift':>6} {'sigma_c %':>9} {'delay win':>9} {'ideal':>6} "
          f"{'ratio':>6} {'held':>5}")
    rows, cpu_rows = [], []
    for name, n_ch, stream, fs in _sequential_systems():
        W = MonitorConfig().window_s
        learn_s = (ARM_WINDOWS + QUARANTINE_WINDOWS + 30) * W    # ~55 windows learnt
        mon = ModalMonitor(n_ch, False, stream_config(sample_rate_hz=fs))
        _feed(mon, stream(learn_s, 1, 1.0), 0.0, fs)
        sig = mon.sequential.series['common'].std        # % (the common series' scatter)
        for k, d in enumerate(shifts_sigma):
            ideal = ideal_delay_windows(d, FALSE_ALARM_WINDOWS)
            run_s = (3.0 * ideal + 3.0) * W      # past the target (twice the ideal)
            m = copy.deepcopy(mon)
            factor = (1.0 - d * sig / 100.0) ** 2         # every mode -d sigma_c
            res = _feed(m, stream(run_s, 10 + k, factor), learn_s, fs)
            flag = next((r.t_end_s for r in res if r.level >= WARN), None)
            delay = None if flag is None else (flag - learn_s) / W
            held = flag is not None and all(r.level >= WARN for r in res if r.t_end_s >= flag)
            rows.append(dict(name=name, shift=d, delay=delay, ideal=ideal, held=held))
            print(f"{name:<38} {d:>5g}s {sig:>9.3f} "
                  + (f'{delay:>9.1f}' if delay is not None else f"{'-':>9}")
                  + f' {ideal:>6.1f} ' + (f'{delay / ideal:>6.2f}' if delay else f"{'-':>6}")
                  + f" {'yes' if held else 'no':>5}")
        # CPU per stream second, the test off (arm 0) and on (armed after 3 windows, so
        # its charts run through most of the stream)
        y = stream(cpu_s, 2, 1.0)
        cpu = {}
        for label, arm in (('off', 0), ('on', 3)):
            spent = []
            _feed(ModalMonitor(n_ch, False, stream_config(sample_rate_hz=fs,
                                                          sequential_arm_windows=arm)),
                  y, 0.0, fs, spent)
            cpu[label] = 1e3 * spent[0] / cpu_s
        cpu_rows.append((name, cpu['off'], cpu['on']))
    print(f"{'CPU per stream second':<38} {'test off ms/s':>14} {'test on ms/s':>13}")
    for name, off, on in cpu_rows:
        print(f'{name:<38} {off:>14.2f} {on:>13.2f}')
    return rows, cpu_rows


# --------------------------------------------------------------------- table 9
def _gap_freqs(r) -> list:
    """Frequencies (Hz) a window names as untracked on purpose: the band survey's
    coverage gaps (WindowResult.coverage, when the monitor has one)."""
    out = []
    for g in getattr(r, 'coverage', None) or []:
        f = g.as_dict().get('freq_hz') if hasattr(g, 'as_dict') else None
        if f is not None:
            out.append(float(f))
    return out


def _feed_stream(mon, stream, duration_s, on_result):
    """Feed ``duration_s`` of ``stream`` to ``mon`` in 0.5 s blocks (as the node does);
    on_result(r) per window, True stops early. Returns the monitor's CPU seconds."""
    fs = stream.system.sample_rate_hz
    block, left, spent = int(round(0.5 * fs)), int(round(duration_s * fs)), 0.0
    while left > 0:
        # simulated 20 blocks at a time (less overhead), handed over block by block
        t = stream.time_s
        chunk = stream.step(min(20 * block, left))
        left -= len(chunk)
        for i in range(0, len(chunk), block):
            c0 = time.thread_time()
            out = mon.add(chunk[i:i + block], t + i / fs)
            spent += time.thread_time() - c0
            if any([on_result(r) for r in out]):
                return spent
    return spent


def _healthy_stats(system, mon, stream, healthy_s):
    """Per window after the baseline: each true mode tracked (a baseline track within
    2 %) or accounted for (tracked, or the window blind or naming a coverage gap within
    2 % of it), non-OK windows, episodes (OK -> WARN/ERROR), windows whose shift passed
    a test; the baseline's modes; the monitor's CPU per stream second."""
    n = len(system.true_hz)
    st = dict(windows=0, tracked=np.zeros(n), accounted=np.zeros(n), non_ok=0, blind=0,
              episodes=0, hits=0, prev=OK, baseline=None, t0=None, t1=None, reasons={})
    true = np.asarray(system.true_hz)

    def seen(r):
        if not r.report.baseline_ready:
            return False
        base = [t for t in r.report.modes if not t.is_new]
        if st['baseline'] is None:
            st['baseline'] = [t.baseline_hz for t in base]
        st['t0'] = r.t_end_s if st['t0'] is None else st['t0']
        st['t1'] = r.t_end_s
        st['windows'] += 1
        seen_hz = np.array([t.freq_hz for t in base if t.missed == 0 and np.isfinite(t.freq_hz)])
        gaps = np.array(_gap_freqs(r))
        for j, f in enumerate(true):
            ok = bool(len(seen_hz)) and np.min(np.abs(seen_hz - f)) <= 0.02 * f
            gap = bool(len(gaps)) and np.min(np.abs(gaps - f)) <= 0.02 * f
            st['tracked'][j] += ok
            st['accounted'][j] += ok or gap or r.blind is not None
            if not ok and (gap or r.blind):
                st['reasons'].setdefault(j, r.blind or 'coverage gap')
        st['non_ok'] += r.level != OK
        st['blind'] += r.blind is not None
        st['episodes'] += r.level != OK and st['prev'] == OK
        st['hits'] += r.severity >= mon.cfg.warn_shift_percent
        st['prev'] = r.level
        return False
    st['cpu_s'] = _feed_stream(mon, stream, healthy_s, seen)
    st['hours'] = 0.0 if st['t0'] is None else (st['t1'] - st['t0']) / 3600.0
    return st


def _shift_delays(mon, stream, shifts_sigma):
    """After the healthy part: σ_w of the common shift (%, the sequential test's healthy
    scatter; a single mode's when no common series), then per shift d a copy of the
    monitor and the stream with every stiffness scaled so that the frequencies move
    -d σ_w: delay to the first non-blind WARN/ERROR (windows of post-change data),
    Lorden's ideal at the same false-alarm ARL, and whether the alarm held to the end
    (run to twice the ideal plus 3 windows, or 5 windows past the flag)."""
    import copy

    from diagnostics.sequential import FALSE_ALARM_WINDOWS, ideal_delay_windows
    seq = mon.sequential
    sig = float('nan')
    if seq is not None:
        s = seq.series.get('common')
        if s is not None and s.n_eff >= seq.arm_windows:
            sig = s.std
        else:
            armed = [x for k, x in seq.series.items()
                     if k != 'common' and x.n_eff >= seq.arm_windows and x.mean]
            if armed:
                sig = 100.0 * armed[0].std / armed[0].mean
    W = mon.cfg.window_s
    out = []
    for d in shifts_sigma:
        ideal = ideal_delay_windows(d, FALSE_ALARM_WINDOWS)
        if not np.isfinite(sig):
            out.append(dict(shift=d, delay=None, ideal=ideal, held=False))
            continue
        m, s2 = copy.deepcopy(mon), copy.deepcopy(stream)
        t_change = s2.time_s
        s2.set_stiffness_factor((1.0 - d * sig / 100.0) ** 2)
        state = dict(flag=None, held=True)

        def on(r, state=state):
            if r.t_end_s < t_change:
                return False
            if state['flag'] is None and r.level >= WARN and r.blind is None:
                state['flag'] = r.t_end_s
            elif state['flag'] is not None:
                state['held'] &= r.level >= WARN
                return r.t_end_s - state['flag'] >= 5 * W
            return False
        _feed_stream(m, s2, (2.0 * ideal + 3.0) * W, on)
        delay = None if state['flag'] is None else (state['flag'] - t_change) / W
        out.append(dict(shift=d, delay=delay, ideal=ideal,
                        held=state['flag'] is not None and state['held']))
    return sig, out


def system_row(system, quick, shifts_sigma=(1.0, 2.0, 5.0), seed=1):
    """Table 9's figures for one system (benchmarks/systems.py): healthy stream, then
    the shifts. A plain function of its arguments (run in a worker process)."""
    logging.disable(logging.WARNING)
    warnings.filterwarnings('ignore')
    cfg = MonitorConfig(sample_rate_hz=system.sample_rate_hz, window_s=system.window_s)
    mon = ModalMonitor(system.n_sensors, len(system.measured), cfg)
    stream = system.stream(seed)
    # --quick: just enough windows for the baseline and the sequential test to arm
    healthy_s = 65.0 * system.window_s if quick else system.meta['healthy_s']
    st = _healthy_stats(system, mon, stream, healthy_s)
    harm = [h for h in system.harmonics_hz
            if any(abs(b - h) <= 0.01 * h for b in (st['baseline'] or []))]
    sig, delays = _shift_delays(mon, stream, shifts_sigma)
    return dict(name=system.name, held_out=system.held_out, fs=system.sample_rate_hz,
                true_hz=list(system.true_hz), window_s=system.window_s, healthy_s=healthy_s,
                harmonics=list(system.harmonics_hz), harmonic_modes=harm, sigma=sig,
                delays=delays, cpu_per_s=st.pop('cpu_s') / healthy_s, **st)


def table_systems(quick, workers=2, skip_opensees=False):
    """Table 9 (--systems): the monitor on systems built without the gearbox simulator
    (benchmarks/systems.py), held-out ones printed apart. Returns the rows."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from diagnostics.sequential import FALSE_ALARM_WINDOWS
    from systems import build_systems
    t0 = time.perf_counter()
    systems, skipped = build_systems(skip_opensees)
    print('\n9. Systems not built with the gearbox simulator (benchmarks/systems.py), '
          'self-configured monitor, 0.5 s blocks' + (' (--quick: shorter healthy streams)'
                                                     if quick else ''))
    for line in skipped:
        print('   ' + line)
    rows = [None] * len(systems)
    # the longest healthy streams first, so that the processes finish together
    order = sorted(range(len(systems)), key=lambda i: -systems[i].meta['healthy_s'])
    with ProcessPoolExecutor(max(1, workers)) as pool:
        jobs = {pool.submit(system_row, systems[i], quick): i for i in order}
        for job in as_completed(jobs):
            rows[jobs[job]] = job.result()
            print(f'   ({systems[jobs[job]].name}: done, {time.perf_counter() - t0:.0f} s)',
                  file=sys.stderr, flush=True)
    hdr = (f"   {'system':<36}{'fs Hz':>6}{'W s':>5}{'modes Hz':>22}{'tracked':>8}"
           f"{'acc.':>6}{'harm=mode':>10}{'hours':>6}{'non-OK':>7}{'blind':>6}{'episodes':>9}"
           f"{'/h':>6}{'design/h':>9}{'hits/win':>9}{'CPU s/s':>8}")
    hdr2 = (f"   {'system':<36}{'sigma_w %':>10}" + ''.join(
        f"{f'{d:g}s delay':>11}{'ideal':>6}{'held':>5}" for d in (1, 2, 5)))
    for held in (False, True):
        part = [r for r in rows if r['held_out'] == held]
        if not part:
            continue
        print(('\n   HELD OUT (never used for tuning)' if held else '\n   tuning set') + ':')
        print(hdr)
        print('   ' + '-' * (len(hdr) - 3))
        for r in part:
            n_w = max(1, r['windows'])
            tr = 100 * float(np.mean(r['tracked'])) / n_w
            ac = 100 * float(np.mean(r['accounted'])) / n_w
            modes = ' '.join(f'{f:.3g}' for f in r['true_hz'])
            design = 3600.0 / (FALSE_ALARM_WINDOWS * r['window_s'])
            rate = r['episodes'] / r['hours'] if r['hours'] else float('nan')
            hm = ('yes ' + ','.join(f'{h:.4g}' for h in r['harmonic_modes'])
                  if r['harmonic_modes'] else ('no' if r['harmonics'] else '-'))
            print(f"   {r['name']:<36}{r['fs']:>6g}{r['window_s']:>5g}{modes[:21]:>22}"
                  f"{tr:>7.0f}%{ac:>5.0f}%{hm:>10}{r['hours']:>6.2f}{r['non_ok']:>7}"
                  f"{r['blind']:>6}{r['episodes']:>9}{rate:>6.2f}{design:>9.4f}"
                  f"{r['hits'] / n_w:>9.1e}{r['cpu_per_s']:>8.3f}")
            per = ', '.join(f"{f:.4g} Hz {100 * t / n_w:.0f}/{100 * a / n_w:.0f}"
                            for f, t, a in zip(r['true_hz'], r['tracked'], r['accounted']))
            print(f"      per mode tracked/accounted %: {per}")
            for j, why in r['reasons'].items():
                print(f"      {r['true_hz'][j]:.4g} Hz untracked: {why}")
        print(hdr2)
        for r in part:
            cells = ''
            for d in r['delays']:
                cells += (f"{d['delay']:>11.1f}" if d['delay'] is not None else f"{'-':>11}") \
                    + f"{d['ideal']:>6.1f}{'yes' if d['held'] else 'no':>5}"
            print(f"   {r['name']:<36}{r['sigma']:>10.4f}{cells}")
    hours = sum(r['hours'] for r in rows)
    eps = sum(r['episodes'] for r in rows)
    wins = sum(r['windows'] for r in rows)
    print(f'\n   total: {hours:.2f} healthy hours after the baselines, {eps} alarm episodes '
          f"({eps / hours if hours else float('nan'):.2f}/h), "
          f"{sum(r['non_ok'] for r in rows)} non-OK of {wins} windows "
          f"({sum(r['blind'] for r in rows)} blind)")
    print('   (tracked: % of windows after the baseline with a baseline track within 2 % of '
          'the true mode, mean over the modes; acc.: tracked, or the window blind or naming a '
          'coverage gap at that mode; harm=mode: a baseline mode within 1 % of a forcing line; '
          'design/h: one false alarm per FALSE_ALARM_WINDOWS independent windows; hits/win: '
          f'windows whose shift passed a test, design {DESIGN_RATE_PER_WINDOW:.0e}; delays in '
          'windows of post-change data, every stiffness scaled so that all modes move '
          '-d sigma_w; ideal: Lorden at the same ARL; -: not flagged, or sigma_w unknown)')
    return rows


# --------------------------------------------------------------------- table 10
# Table 10's systems (benchmarks/systems.py names): healthy, independent of the project's
# simulators, at least 3 sensors (a gain step needs 3); the level-cycled chain and the
# traffic-loaded deck are the non-stationary ones
SENSOR_SYSTEMS = ('8-mass chain, 30 min', '6-mass chain, level x10', '4-storey frame (OpenSees)',
                  'steel plate + 2 motor lines', 'two-span deck, traffic (OpenSees)')
SENSOR_FAULT_KIND = {'dropout': 'dropout', 'constant': 'constant', 'gain x0.1': 'gain step',
                     'gain x10': 'gain step', 'clipping': 'clipping', 'spikes': 'spikes',
                     'hum': 'hum', 'nan': 'missing', 'missing rows': None, 'encoder': None}
ENCODER_CODE_SD = 0.5        # 'encoder': ch1 in codes of 0.5 std of its quietest 10 s
SENSOR_DAMAGE_FAULTS = ('gain x10', 'constant', 'clipping')   # a stiffness loss during these
SENSOR_DAMAGE_FACTOR = 0.85                        # every stiffness x0.85: modes -7.8 %
_SENSOR_LENGTH_HINT = {'4-storey frame (OpenSees)': 3.0, '6-mass chain, level x10': 2.0,
                       'two-span deck, traffic (OpenSees)': 2.0}   # relative CPU per record
SENSOR_SETTLE_S = 5.0        # named % counts the windows ending this long after the onset
_SENSOR_CACHE = {}


def _sensor_record(name, quick, damaged=False, seed=5):
    """(system, times s, samples (n, sensors), fault span s, stiffness change s or None,
    baseline-ready s) of one table-10 system: healthy for the baseline and one window, a
    fault span of 6 windows (3 with --quick, at least 30 s), then EVIDENCE_S and 1.5
    windows to re-admit the channel.
    The baseline-ready time comes from a first healthy run (cached per process)."""
    from diagnostics.sensor_health import EVIDENCE_S
    from systems import build_systems
    key = (name, quick, damaged)
    if key in _SENSOR_CACHE:
        return _SENSOR_CACHE[key]
    if 'systems' not in _SENSOR_CACHE:
        _SENSOR_CACHE['systems'] = {s.name: s for s in build_systems()[0]}
    system = _SENSOR_CACHE['systems'][name]
    fs, W = system.sample_rate_hz, system.window_s
    ready = _SENSOR_CACHE.get(('ready', name))
    if ready is None:
        probe = system.stream(seed)
        mon = ModalMonitor(system.n_sensors, False, MonitorConfig(sample_rate_hz=fs,
                                                                  window_s=W))
        block = int(round(0.5 * fs))
        while ready is None and probe.time_s < 20 * W:
            t0 = probe.time_s
            for r in mon.add(probe.step(block), t0):
                ready = r.t_end_s if r.report.baseline_ready and ready is None else ready
        ready = ready if ready is not None else 20 * W
        _SENSOR_CACHE[('ready', name)] = ready
    start = np.ceil(ready + W)
    span = (start, start + max(30.0, (3 if quick else 6) * W))
    change = span[0] + 0.4 * (span[1] - span[0]) if damaged else None
    stream = system.stream(seed)
    # after the fault: counts over EVIDENCE_S forget it, then a window to re-admit it
    n = int(round((span[1] + EVIDENCE_S + 1.5 * W) * fs))
    if change is None:
        y = stream.step(n)
    else:
        k = int(round(change * fs))
        first = stream.step(k)
        stream.set_stiffness_factor(SENSOR_DAMAGE_FACTOR)
        y = np.vstack([first, stream.step(n - k)])
    out = (system, np.arange(n) / fs, y, span, change, ready)
    _SENSOR_CACHE[key] = out
    return out


def sensor_fault_row(name, kind, quick, damaged=False, channel=1):
    """Table 10's figures for one system and fault (``kind`` of SENSOR_FAULT_KIND or
    'none') on ``channel``, the record conditioned and fed as cm_sim analyze does
    (diagnostics/record.py: 0.5 s blocks, gaps told). A plain function of its arguments
    (run in a worker process)."""
    from diagnostics.cli import CSV_BLOCK_S
    from diagnostics.record import condition_record, dropped_before, feed_record
    from diagnostics.synthetic import inject_sensor_fault
    logging.disable(logging.WARNING)
    warnings.filterwarnings('ignore')
    system, t, y, span, change, ready = _sensor_record(name, quick, damaged)
    fs, W = system.sample_rate_hz, system.window_s
    names = [f'ch{i}' for i in range(system.n_sensors)]
    keep_rows = np.ones(len(t), dtype=bool)
    if kind == 'missing rows':      # 2 % of the span's rows lost, in 0.1 s runs
        run = max(1, int(round(0.1 * fs)))
        a, b = int(span[0] * fs), int(span[1] * fs)
        for s0 in np.linspace(a, b - run, max(1, int(0.02 * (b - a) / run))).astype(int):
            keep_rows[s0:s0 + run] = False
    elif kind == 'encoder':         # a healthy channel in coarse codes: nothing to name
        y = y.copy()
        n10 = int(10 * fs)
        quiet = np.min(np.std(y[:len(y) // n10 * n10, channel].reshape(-1, n10), axis=1))
        y[:, channel] = np.round(y[:, channel] / (ENCODER_CODE_SD * quiet)) \
            * (ENCODER_CODE_SD * quiet)
    elif kind != 'none':
        y = inject_sensor_fault(t, y, channel, kind, span)
    y0 = _SENSOR_CACHE[(name, quick, damaged)][2]
    sel = (t >= span[0]) & (t < span[1])
    # the share of the span's samples the fault changed (clipping at 50 % of the record's
    # peak changes few samples of a channel whose peak came from a louder part)
    hit = ~keep_rows[sel] if kind == 'missing rows' else ~(y[sel, channel] == y0[sel, channel])
    changed = 100.0 * float(np.mean(hit))
    # the fault shows from its first changed sample on (clipping at a level the signal
    # reaches late in the span changes nothing before): the span's windows from then
    seen_s = float(t[sel][np.argmax(hit)]) if hit.any() else float(span[0])
    t, y = t[keep_rows], y[keep_rows]
    keep, _ = condition_record(t, y, names)
    tk, yk = t[keep], y[keep]
    block_id = np.rint((tk - tk[0]) * fs).astype(np.int64) // max(1, round(CSV_BLOCK_S * fs))
    mon = ModalMonitor(system.n_sensors, False, MonitorConfig(sample_rate_hz=fs, window_s=W),
                       channel_names=names)
    c0 = time.process_time()
    res = feed_record(mon, tk, yk, block_id, dropped_before(y, keep))
    cpu = time.process_time() - c0
    want = SENSOR_FAULT_KIND.get(kind)
    tag = f'sensor {names[channel]}: {want}'
    true = np.asarray(system.true_hz)
    in_fault = [r for r in res if seen_s + SENSOR_SETTLE_S <= r.t_end_s <= span[1]]
    named = [any(s.startswith(tag) for s in r.sensor_faults) for r in in_fault]
    first = next((r.t_end_s for r in res if r.t_end_s >= seen_s
                  and any(s.startswith(tag) for s in r.sensor_faults)), None)
    tracked = []
    for r in in_fault:
        f = np.array([m.freq_hz for m in r.report.modes if not m.is_new and m.missed == 0
                      and np.isfinite(m.freq_hz)])
        tracked.append(sum(bool(len(f)) and np.min(np.abs(f - f0)) <= 0.02 * f0 for f0 in true))
    after = [r for r in res if change is not None and r.t_end_s >= change]
    flag = next((r.t_end_s for r in after if r.level != OK and not r.blind), None)
    return dict(name=name, kind=kind, held_out=system.held_out, fs=fs, window_s=W, changed=changed,
                n_sensors=system.n_sensors, n_modes=len(true), ready=ready, span=span,
                change=change, windows=len(in_fault),
                named=100.0 * np.mean(named) if named and want else None,
                to_name=None if first is None or not want else first - seen_s,
                seen=seen_s - span[0],
                # nothing to name (none, missing rows, encoder): any channel named is wrong
                wrong=sum(any(not want or not s.startswith(f'sensor {names[channel]}:')
                              for s in r.sensor_faults) for r in res),
                claims=sum(r.level != OK and not r.blind and (change is None
                                                              or r.t_end_s < change)
                           for r in res),
                tracked=float(np.mean(tracked)) if tracked else float('nan'),
                back=channel not in mon.health.faults,
                flag_delay=None if flag is None else flag - change,
                end_level=NAMES[res[-1].level] if res else '-',
                named_after=(100.0 * np.mean(still) if (still := [
                    any(s.startswith(tag) for s in r.sensor_faults) for r in after
                    if seen_s + SENSOR_SETTLE_S <= r.t_end_s <= span[1]]) and want else None),
                cpu_per_s=cpu / max(1e-9, tk[-1] - tk[0]))


def table_sensor_faults(quick=False, workers=2):
    """Table 10 (--sensor): each fault of SENSOR_FAULT_KIND on one channel (ch1) of the
    SENSOR_SYSTEMS, output-only, fed as cm_sim analyze feeds a CSV; then the same
    systems with a real stiffness loss during a sensor fault. Per case: named % of the
    fault's windows (from SENSOR_SETTLE_S after its onset to its end) naming the fault on
    its channel, the time to name it (s of stream after the onset, to the first window
    naming it), windows naming a healthy channel, windows at WARN/ERROR not blind (a
    stiffness change claimed; with damage: before the loss only), mean true modes
    tracked within 2 % in the fault's windows against the healthy run's, the channel
    re-admitted by the end. Returns the rows."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    t0 = time.perf_counter()
    # --quick: the four systems without the plate (at 1 kHz the dearest), one damage fault
    names = [s for s in SENSOR_SYSTEMS if not quick or 'plate' not in s]
    jobs = [(s, k, quick, False) for s in names for k in ('none',) + tuple(SENSOR_FAULT_KIND)]
    jobs += [(s, k, quick, True) for s in names
             for k in (SENSOR_DAMAGE_FAULTS[:1] if quick else SENSOR_DAMAGE_FAULTS)]
    # the longest records first, so that the processes finish together
    jobs.sort(key=lambda j: -_SENSOR_LENGTH_HINT.get(j[0], 1.0))
    rows = [None] * len(jobs)
    with ProcessPoolExecutor(max(1, workers)) as pool:
        futs = {pool.submit(sensor_fault_row, *j): i for i, j in enumerate(jobs)}
        for f in as_completed(futs):
            rows[futs[f]] = r = f.result()
            print(f"   ({r['name']}, {r['kind']}{', damage' if r['change'] else ''}: "
                  f'{time.perf_counter() - t0:.0f} s)', file=sys.stderr, flush=True)
    print(f'\nTable 10: sensor faults on one channel (ch1), named and set aside, output-only, '
          f'fed as cm_sim analyze feeds a CSV{" (--quick: 3-window fault spans)" if quick else ""}')
    healthy = {r['name']: r for r in rows if r['kind'] == 'none' and not r['change']}
    hdr = (f"   {'system':<34} {'fault':<12} {'changed %':>9} {'seen s':>6} {'named %':>8} "
           f"{'to name s':>9} "
           f"{'healthy ch':>10} "
           f"{'claims':>7} {'modes':>11} {'back':>5}")
    for held in (False, True):
        part = [r for r in rows if r['held_out'] == held and not r['change']]
        if not part:
            continue
        print(('\n   HELD OUT (never used for tuning)' if held else '\n   tuning set') + ':')
        for name in dict.fromkeys(r['name'] for r in part):
            h = healthy[name]
            print(f"   {name}: {h['fs']:g} Hz, {h['n_sensors']} sensors, {h['n_modes']} modes, "
                  f"window {h['window_s']:g} s, baseline at {h['ready']:.0f} s, fault "
                  f"{h['span'][0]:.0f}-{h['span'][1]:.0f} s ({h['windows']} windows), "
                  f"CPU {h['cpu_per_s']:.3f} s/s")
        print(hdr)
        print('   ' + '-' * (len(hdr) - 3))
        for r in part:
            h = healthy[r['name']]
            pct = '-' if r['named'] is None else f"{r['named']:.1f}"
            delay = '-' if r['to_name'] is None else f"{r['to_name']:.1f}"
            modes = f"{r['tracked']:.1f}/{h['tracked']:.1f}"
            print(f"   {r['name'][:34]:<34} {r['kind']:<12} {r['changed']:>9.2f} "
                  f"{r['seen']:>6.1f} {pct:>8} {delay:>9} "
                  f"{r['wrong']:>10} "
                  f"{r['claims']:>7} {modes:>11} {'yes' if r['back'] else 'no':>5}")
    print(f'\n   with a real stiffness loss (every stiffness x{SENSOR_DAMAGE_FACTOR:g}) 40 % into '
          'the fault span:')
    hdr2 = (f"   {'system':<34} {'fault':<12} {'flagged after s':>15} {'end level':>9} "
            f"{'still named %':>13} {'healthy ch':>10} {'claims before':>13}")
    print(hdr2)
    print('   ' + '-' * (len(hdr2) - 3))
    for r in (r for r in rows if r['change']):
        flag = '-' if r['flag_delay'] is None else f"{r['flag_delay']:.1f}"
        still = '-' if r['named_after'] is None else f"{r['named_after']:.0f}"
        print(f"   {r['name'][:34]:<34} {r['kind']:<12} {flag:>15} {r['end_level']:>9} "
              f"{still:>13} {r['wrong']:>10} {r['claims']:>13}")
    print('   (changed %: samples of the span the fault changed (rows: lost); named %: '
          f'windows of the fault (ending {SENSOR_SETTLE_S:g} s after its first changed '
          'sample, seen s after the span\'s start, or later) naming it on ch1, target >= '
          '95; to name: s from that sample; healthy ch: '
          'windows naming another channel, target 0; claims: windows at WARN/ERROR not '
          'blind, target 0 (the none row: the healthy run); modes: true modes tracked within '
          '2 % per fault window, mean, against the healthy run over the same span; back: ch1 '
          're-admitted by the end; missing rows: 2 % of the rows lost on every channel, '
          'gaps, no sensor to name; encoder: a healthy ch1 in codes of '
          f'{ENCODER_CODE_SD:g} std of its quietest 10 s, nothing to name (healthy ch: any '
          'channel named); flagged after: the first non-blind WARN/ERROR window '
          'after the loss, s of stream; still named %: of the fault\'s windows after the '
          'loss)')
    print(f'   wall time {time.perf_counter() - t0:.0f} s with {max(1, workers)} worker(s)')
    return rows


# --------------------------------------------------------------------- table 11
def table_monitor_cpu(spans_s=((0.0, 30.0), (60.0, 120.0)), block=1250, repeats=3):
    """Table 11 (issue 26): CPU ms per stream second (this thread) of one default monitor
    on gearbox 1's stream (seed 1, input + 5 responses at FS) in blocks of ``block``
    samples, over each of ``spans_s`` (s of stream: the first while it learns its baseline,
    a fleet benchmark's whole run; the second steady, the survey thinned), the median of
    ``repeats`` monitors fed the same blocks; and the part of each stage (CPU_STAGES;
    'rest': tracking, detector, statuses)."""
    sim = GearboxSimulator(sample_rate_hz=FS, seed=1)
    blocks = [sim.step(block) for _ in range(int(round(spans_s[-1][1] * FS / block)))]
    t_block = [b[0, 0] for b in blocks]
    runs = []
    for _ in range(repeats):
        mon = ModalMonitor(blocks[0].shape[1] - 2, True, MonitorConfig(sample_rate_hz=FS, **STREAM))
        spent = collections.Counter()
        time_stages(mon, spent)
        parts, fed = [], 0
        for lo, hi in spans_s:
            for b in blocks[fed:int(np.searchsorted(t_block, lo - 1e-9))]:    # not measured
                mon.add(b[:, 1:], b[0, 0])
            fed = int(np.searchsorted(t_block, lo - 1e-9))
            stop = int(np.searchsorted(t_block, hi - 1e-9))
            before = collections.Counter(spent)
            t0 = time.thread_time()
            for b in blocks[fed:stop]:
                mon.add(b[:, 1:], b[0, 0])
            spent['total'] += time.thread_time() - t0
            fed = stop
            part = collections.Counter({k: v - before[k] for k, v in spent.items()})
            part['rest'] = part['total'] - sum(part[label] for label, _, _ in CPU_STAGES)
            parts.append(part)
        runs.append(parts)
    print(f'\n11. CPU per stream second of one monitor (ms/s, this thread; gearbox at {FS:g} Hz, '
          f'input + 5 responses, {block / FS:g} s blocks, median of {repeats})')
    print(f"{'stage':<18}" + ''.join(f"{f'{lo:g}-{hi:g} s':>14}" for lo, hi in spans_s))
    out = {}
    for label in ('total',) + tuple(label for label, _, _ in CPU_STAGES) + ('rest',):
        out[label] = [1e3 * float(np.median([r[i][label] for r in runs])) / (hi - lo)
                      for i, (lo, hi) in enumerate(spans_s)]
        print(f'{label:<18}' + ''.join(f'{ms:>14.2f}' for ms in out[label]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='fewer rows and 6 simulated minutes')
    ap.add_argument('--hours', type=float, default=None, help='healthy hours per noise level')
    ap.add_argument('--no-pyoma', action='store_true', help='skip the pyOMA2 column')
    ap.add_argument('--tables', default='1,2,3,4,5,6,7',
                    help='comma-separated tables to run (default all: 1-7; 4 needs 3); '
                         'the targets of the tables not run are not checked')
    ap.add_argument('--alarms', action='store_true',
                    help="table 7: print each alarm's tests (z, critical value, s_b, n, "
                         "n_eff, sigma_w, fitted bandwidth over the Welch resolution)")
    ap.add_argument('--hop-s', type=float, default=None,
                    help="tables 2-4: the monitor's hop in s (default: derived, ~0.8 s; a "
                         "fleet's lever, see README)")
    ap.add_argument('--steady-hops', type=int, default=None,
                    help='tables 2-4, 6, 7: fit the long window every this many hops while '
                         'steady (default: MonitorConfig.steady_hops; 1 = every hop)')
    ap.add_argument('--full', action='store_true',
                    help='table 3 at 10 %% noise as well (another ~3 min)')
    ap.add_argument('--systems', action='store_true',
                    help='table 9 only: the monitor on systems independent of the gearbox '
                         '(benchmarks/systems.py; about 20 min, --quick a few)')
    ap.add_argument('--workers', type=int, default=2,
                    help='table 9: systems run in this many processes (default 2)')
    ap.add_argument('--no-opensees', action='store_true',
                    help='table 9: leave out the openseespy systems')
    ap.add_argument('--sequential', action='store_true',
                    help='table 8 only: the sequential test\'s delays and CPU (a few minutes)')
    ap.add_argument('--cpu', action='store_true',
                    help="table 11 only: the monitor's CPU per stream second, by stage (~1 min)")
    ap.add_argument('--sensor', action='store_true',
                    help='table 10 only: sensor faults named and set aside on the systems '
                         'of SENSOR_SYSTEMS, then during a stiffness loss (--quick: shorter '
                         'fault spans, one damage fault; --workers N processes)')
    a = ap.parse_args(argv)
    if a.hop_s is not None and not 0.05 <= a.hop_s <= 60.0:
        ap.error(f'--hop-s {a.hop_s:g}: expected 0.05-60 s')
    if a.steady_hops is not None and a.steady_hops < 1:
        ap.error(f'--steady-hops {a.steady_hops}: expected >= 1')
    STREAM.update({k: v for k, v in (('hop_s', a.hop_s), ('steady_hops', a.steady_hops))
                   if v is not None})
    logging.disable(logging.WARNING)
    warnings.filterwarnings('ignore')
    os.environ.setdefault('TQDM_DISABLE', '1')
    with_pyoma = not a.no_pyoma and pyoma_available()
    if not with_pyoma:
        print('pyOMA2 column skipped: install it with  .venv/bin/pip install pyoma-2==1.4.3  '
              '(benchmark only; pulls pandas, scikit-learn, pydantic)')
    hours = a.hours if a.hours is not None else (0.1 if a.quick else 1.0)
    ident = [('healthy N3 1% noise', 3, 0.01, 1.0, None),
             ('healthy N3 5% noise', 3, 0.05, 1.0, None),
             ('healthy N3 10% noise', 3, 0.10, 1.0, None),
             ('healthy N4 5% noise', 4, 0.05, 1.0, None),
             ('k x0.98 N3 5%', 3, 0.05, 0.98, None),
             ('k x0.95 N3 5%', 3, 0.05, 0.95, None),
             ('k x0.9 N3 5%', 3, 0.05, 0.90, None),
             ('k x0.8 N3 5% (Table 2)', 3, 0.05, 0.80, None),
             ('k x0.8 N4 5%', 4, 0.05, 0.80, None),
             ('planet1 meshes 0.5 N3 5%', 3, 0.05, 1.0, planet_factors(3)),
             ('planet1 meshes 0.5 N4 5%', 4, 0.05, 1.0, planet_factors(4))]
    det = [('k x0.98 N3 5%', 3, 0.05, 0.98, None, WARN),
           ('k x0.95 N3 5%', 3, 0.05, 0.95, None, WARN),
           ('k x0.9 N3 5%', 3, 0.05, 0.90, None, ERROR),
           ('k x0.8 N3 1% (Table 2)', 3, 0.01, 0.80, None, ERROR),
           ('k x0.8 N3 5% (Table 2)', 3, 0.05, 0.80, None, ERROR),
           ('k x0.8 N3 10% (Table 2)', 3, 0.10, 0.80, None, ERROR),
           ('k x0.98 N3 10%', 3, 0.10, 0.98, None, WARN),
           ('k x0.98 N4 5%', 4, 0.05, 0.98, None, WARN),
           ('k x0.8 N4 5%', 4, 0.05, 0.80, None, ERROR),
           ('planet1 meshes 0.5 N3 5%', 3, 0.05, 1.0, planet_factors(3), ERROR),
           ('planet1 meshes 0.5 N4 5%', 4, 0.05, 1.0, planet_factors(4), ERROR)]
    if a.quick:
        ident = [ident[1], ident[3], ident[7], ident[9]]
        det = [det[0], det[4], det[9]]
    print(f'diagnostics benchmark: gearbox_sim core at {FS:g} Hz, python {sys.version.split()[0]}, '
          f'numpy {np.__version__}')
    try:
        tables = {int(t) for t in a.tables.split(',') if t.strip()}
    except ValueError:
        ap.error(f'--tables: comma-separated numbers 1-7, got {a.tables!r}')
    if not tables or not tables <= set(range(1, 8)):
        ap.error(f'--tables: numbers 1-7, got {a.tables!r}')
    t_all = time.perf_counter()
    if a.systems:
        rows9 = table_systems(a.quick, a.workers, a.no_opensees)
        print(f'\nbenchmark wall time {time.perf_counter() - t_all:.0f} s')
        return 0 if rows9 else 1
    if a.cpu:
        table_monitor_cpu()
        print(f'\ntotal {time.perf_counter() - t_all:.0f} s')
        return 0
    if a.sensor:
        table_sensor_faults(a.quick, a.workers)
        print(f'\ntotal {time.perf_counter() - t_all:.0f} s')
        return 0
    if a.sequential:
        rows8, cpu8 = table_sequential()
        print('\nTargets')
        for r in rows8:
            ok8 = r['delay'] is not None and r['delay'] <= 2.0 * max(r['ideal'], 1.0) \
                and r['held']
            print(f"  [{'PASS' if ok8 else 'FAIL'}] {r['name']}, {r['shift']:g} sigma: "
                  'flagged within twice the ideal delay (at least one window) and held')
        return 0
    rows1 = table_identification(ident, 2 if a.quick else 3, with_pyoma) if 1 in tables else []
    rows2 = table_detection(det) if 2 in tables else []
    rows3, computes, med_ms = [], None, None
    if tables & {3, 4}:
        rows3, computes = table_false_alarms(hours, [0.05, 0.10] if a.full else [0.05])
        med_ms = print_compute(computes)
    rows5 = table_pyoma_example(with_pyoma) if 5 in tables else None
    rows6 = table_sweep(120.0 if a.quick else 600.0, 30.0) if 6 in tables else []
    rows7 = table_short_streams(10 if a.quick else 30, show_alarms=a.alarms) \
        if 7 in tables else []

    print('\nTargets')
    ok = []

    def check(text, passed):
        ok.append(passed)
        print(f"  [{'PASS' if passed else 'FAIL'}] {text}")
    at5 = [r for r in rows1 if r['noise'] == 0.05]
    if at5:
        lscf5 = float(np.median([r['med']['frf'] for r in at5]))
        check(f'median frequency error at 5 % noise, 10 s windows: {lscf5:.4f} % (LSCF) <= 0.1 %',
              lscf5 <= 0.1)
    crack = [r for r in rows2 if r['factor'] == 0.8 and r['mesh'] is None]
    if crack:
        worst = max((r['first'][ERROR] if r['first'][ERROR] is not None else np.inf)
                    for r in crack)
        check(f'Table 2 crack (x0.8) ERROR within 5 s of onset: worst {worst:.2f} s',
              worst <= 5.0)
    two = [r for r in rows2 if r['factor'] == 0.98]
    if two:
        check('2 % stiffness loss flagged WARN: ' + ', '.join(
            f"{r['name']} {NAMES[r['reached']]}" for r in two),
            all(r['reached'] >= WARN for r in two))
    if rows2 or rows3:
        fa = sum(r['bad'] for r in rows3) + sum(r['false'] for r in rows2)
        check(f'false alarms: {fa} non-OK windows'
              + (f' over {hours:g} h per noise level healthy' if rows3 else '')
              + (' and before every onset' if rows2 else ''), fa == 0)
    if med_ms is not None:
        check(f'compute per window {med_ms:.2f} ms (median CPU time of the analysis) <= 10 ms',
              med_ms <= 10.0)
    if with_pyoma and rows1:
        err_o = float(np.median([r['med']['ssi'] for r in rows1]))
        err_p = float(np.nanmedian([r['med']['pyoma'] for r in rows1]))  # nan: found none
        err_l = float(np.median([r['med']['frf'] for r in rows1]))
        spur_o = sum(r['bad']['ssi'][0] + r['bad']['ssi'][1] for r in rows1)
        spur_p = sum(r['bad']['pyoma'][0] + r['bad']['pyoma'][1] for r in rows1)
        ratio = float(np.median([r['ratio'] for r in rows1]))
        check(f'vs pyOMA2 SSI-cov (same windows, automatic): median error ours SSI {err_o:.4f} %, '
              f'ours LSCF {err_l:.4f} %, pyOMA2 {err_p:.4f} %; spurious+missed ours SSI {spur_o}, '
              f'pyOMA2 {spur_p}', err_o <= err_p and spur_o <= spur_p)
        check(f'speed vs pyOMA2: ours SSI {ratio:.0f}x faster per window (>= 5x)', ratio >= 5)
    if rows5 is not None:
        o = rows5['ours']
        check(f"pyOMA2 example, ours: all 5 modes in {o['all5']}/{o['windows']} windows "
              f"(>= 95 %)", o['all5'] >= 0.95 * o['windows'])
        check(f"pyOMA2 example, ours: {o['non_ok']} non-OK windows (0)", o['non_ok'] == 0)
        if 'pyOMA2' in rows5:
            p = rows5['pyOMA2']
            check(f"pyOMA2 example: median frequency error ours {o['ferr']:.3f} % <= pyOMA2 "
                  f"{p['ferr']:.3f} %", o['ferr'] <= p['ferr'])
            check(f"pyOMA2 example: ours {p['ms'] / o['ms']:.1f}x faster per window (>= 5x)",
                  p['ms'] >= 5 * o['ms'])
    if rows6:
        fa6 = sum(r['non_ok'] for r in rows6)
        check(f'sweep: {fa6} non-OK healthy windows over {len(rows6)} systems (0)', fa6 == 0)
        short = [r for r in rows6 if r['found'] < r['expected']]
        check('sweep: every mode found (median per window) on '
              f'{len(rows6) - len(short)}/{len(rows6)} systems'
              + ''.join(f"; {r['kind']} zeta {100 * r['zeta']:g} % {r['found']:.0f}/"
                        f"{r['expected']}" for r in short), not short)
        late = [r for r in rows6 if r['flag'] is None]
        check(f'sweep: the 2 % stiffness loss flagged within 90 s on {len(rows6) - len(late)}'
              f'/{len(rows6)} chains (worst '
              + (f"{max(r['flag'] for r in rows6):.1f} s)" if not late else 'not flagged)'),
              not late)
    if rows7:
        from scipy.stats import poisson
        n7, w7 = sum(r['alarms'] for r in rows7), sum(r['windows'] for r in rows7)
        worst7 = max(r['rate'] for r in rows7)
        # a row of a few hundred windows with one alarm reads above the rate by chance:
        # pooled, the rate is below the design rate, and no row holds significantly more
        # alarms than the design rate lets it expect (Poisson, p < 0.01)
        p_row = min(poisson.sf(r['alarms'] - 1, DESIGN_RATE_PER_WINDOW * r['windows'])
                    for r in rows7)
        check(f'short healthy streams: {n7} alarms in {w7} windows, {n7 / w7:.1e} per window '
              f'(< {DESIGN_RATE_PER_WINDOW:.0e}, the design rate); worst row {worst7:.1e} '
              f'(p = {p_row:.2f} at the design rate, >= 0.01)',
              n7 / w7 < DESIGN_RATE_PER_WINDOW and p_row >= 0.01)
        cov = [r['coverage'] for r in rows7]
        check(f'freq_std coverage on short healthy streams: std of z {min(cov):.2f}-'
              f'{max(cov):.2f} (0.7-1.3)', all(0.7 <= c <= 1.3 for c in cov))
    print(f'\nbenchmark wall time {time.perf_counter() - t_all:.0f} s')
    return 0 if all(ok) else 1


if __name__ == '__main__':
    sys.exit(main())
