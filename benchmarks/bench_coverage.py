"""Coverage from the data (diagnostics/survey.py): what the survey finds, what window it
chooses, when a storey-stiffness loss is flagged with the default window and with the
chosen one, and what the survey costs on the gearbox.

    ./run python benchmarks/bench_coverage.py [--seconds 300]

Systems: test/chain_support.py (scipy): a 3-storey shear frame at 200 Hz (modes 1.97,
5.52, 7.97 Hz; storey 2 loses 10 % at a third of the stream: first mode -1.9 %), a
3-mass chain whose fundamental is 0.9 Hz at 100 Hz; the gearbox simulator at 5 kHz.
"""
import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))

import numpy as np  # noqa: E402
from chain_support import chain, shear_frame, simulate_chain, simulate_frame  # noqa: E402

from diagnostics.detector import NAMES, OK, WARN  # noqa: E402
from diagnostics.monitor import ModalMonitor, MonitorConfig  # noqa: E402
from diagnostics.survey import SpectralSurvey  # noqa: E402

K_N_M = 773.0


def feed(mon, y, fs, block_s=1.0):
    res, step = [], int(block_s * fs)
    cpu = time.thread_time()
    for i in range(0, len(y), step):
        res += mon.add(y[i:i + step])
    return res, time.thread_time() - cpu


def frame_rows(seconds):
    fs, t_change = 200.0, seconds / 3.0
    y = simulate_frame(fs, [(t_change, [K_N_M] * 3),
                            (seconds - t_change, [K_N_M, 0.9 * K_N_M, K_N_M])], seed=7)
    sv = SpectralSurvey(3, fs)
    sv.add(y[:int(40 * fs)])
    print(f'frame survey (40 s): {[(round(p.freq_hz, 3), round(p.prominence_db, 1)) for p in sv.peaks()]}'
          f' true {np.round(shear_frame([K_N_M] * 3)[1], 3).tolist()}')
    print(f"{'frame, 200 Hz':<26} {'window s':>8} {'band lo Hz':>10} {'baseline s':>10} "
          f"{'flagged s':>9} {'false':>5}  coverage / choice")
    for name, cfg in (('default (10 s fixed)', MonitorConfig(sample_rate_hz=fs)),
                      ('window_auto', MonitorConfig(sample_rate_hz=fs, window_auto=True))):
        mon = ModalMonitor(3, False, cfg)
        res, _ = feed(mon, y, fs)
        ready = [r for r in res if r.report.baseline_ready]
        # a modes' own alarm (not the coverage lift, not blind) after the change
        flag = next((r.t_end_s for r in ready if r.t_end_s > t_change
                     and r.tracking_level >= WARN and r.blind is None), float('nan'))
        false = sum(r.tracking_level != OK for r in ready if r.t_end_s < t_change)
        note = mon.window_choice or (res[-1].coverage[0].message if res[-1].coverage else '')
        print(f'{name:<26} {mon.cfg.window_s:>8g} {mon.cfg.band_hz[0]:>10.3g} '
              f'{ready[0].t_end_s if ready else float("nan"):>10.1f} {flag:>9.1f} '
              f'{false:>5}  {note}')


def chain_row():
    M, K, C, f = chain(3, k_top_n_m=160.0)
    fs = 100.0
    y = simulate_chain(M, K, C, fs, 150.0, seed=8)[1]
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, window_auto=True))
    res, _ = feed(mon, y, fs)
    base = [round(t.baseline_hz, 3) for t in res[-1].report.modes if not t.is_new]
    print(f'chain {f[0]:.3f} Hz at 100 Hz, window_auto: {mon.window_choice}; '
          f'baseline {base} Hz, final {NAMES[res[-1].level]}')


def gearbox_row():
    from gearbox_sim.simulator import GearboxSimulator
    sim = GearboxSimulator(sample_rate_hz=5000.0, seed=1, noise_rel=0.05)
    data = sim.step(5000 * 60)[:, 1:]
    for name, kw in (('survey off', dict(survey=False)),
                     ('survey + window_auto', dict(window_auto=True))):
        mon = ModalMonitor(data.shape[1] - 1, True, MonitorConfig(sample_rate_hz=5000.0, **kw))
        res, cpu = feed(mon, data, 5000.0, block_s=0.02)
        ready = next(r.t_end_s for r in res if r.report.baseline_ready)
        print(f'gearbox 60 s, {name:<22} CPU {1e3 * cpu / 60.0:6.2f} ms per stream s, '
              f'baseline at {ready:.1f} s, coverage {len(res[-1].coverage)}, '
              f'final {NAMES[res[-1].level]}')


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--seconds', type=float, default=300.0, help='frame stream length (s)')
    args = ap.parse_args()
    frame_rows(args.seconds)
    chain_row()
    gearbox_row()


if __name__ == '__main__':
    main()
