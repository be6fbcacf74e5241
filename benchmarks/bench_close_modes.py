"""Close modes: how often a window holds both members of each pair (no ROS).

    .venv/bin/python benchmarks/bench_close_modes.py                 # 240 s, ~1 min
    .venv/bin/python benchmarks/bench_close_modes.py --seconds 600 --seed 2

System: systems.py's two coupled 4-storey frames (scipy, pairs 1.2-1.3 % apart, 1.5 %
damping, in phase and in opposition), 100 Hz, 60 s windows, the public monitor. Printed
per pair: the % of windows identifying both members (each within 0.5 % of its true
frequency), with the pole-cluster split (modal_id.select_modes) and without it
(distinct_mac=-1, refitted on the same windows' spectra).
"""
import argparse
import logging
import os
import sys
import time
import warnings

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..')
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'benchmarks'))
sys.path.insert(0, os.path.join(ROOT, 'test'))

from diagnostics.modal_id import identify_ssi  # noqa: E402
from diagnostics.monitor import ModalMonitor, MonitorConfig  # noqa: E402
from systems import build_systems  # noqa: E402
from test_diagnostics_modes import _feed, _pairs_resolved  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=240.0, help='stream (s)')
    ap.add_argument('--seed', type=int, default=1)
    a = ap.parse_args(argv)
    logging.disable(logging.WARNING)
    warnings.filterwarnings('ignore')
    frames = next(s for s in build_systems(skip_opensees=True)[0]
                  if 'coupled 4-storey' in s.name)
    true = np.asarray(frames.true_hz)
    mon = ModalMonitor(frames.n_sensors, 0, MonitorConfig(
        sample_rate_hz=frames.sample_rate_hz, window_s=frames.window_s))
    cpu = time.process_time()
    res = [r for r in _feed(mon, frames.stream(a.seed), a.seconds)
           if r.t_end_s > frames.window_s + 1.0 and r.spectra is not None]
    c = mon.cfg
    counts = {True: np.zeros(len(true) // 2), False: np.zeros(len(true) // 2)}
    for r in res:
        for split in (True, False):
            kw = {} if split else dict(distinct_mac=-1.0)
            modes = identify_ssi(r.spectra, mon.outs, c.band_hz, block_rows=c.ssi_block_rows,
                                 max_order=c.ssi_max_order, **kw)[0]
            counts[split] += _pairs_resolved(modes, true)
    n = max(1, len(res))
    print(f'{frames.name}, {a.seconds:g} s, seed {a.seed}: {len(res)} whole windows '
          f'({time.process_time() - cpu:.0f} s CPU)')
    print(f"{'pair Hz':<18}{'both, split %':>14}{'both, no split %':>18}")
    for k in range(len(true) // 2):
        pair = f'{true[2 * k]:.3f}/{true[2 * k + 1]:.3f}'
        print(f'{pair:<18}{100 * counts[True][k] / n:>14.0f}{100 * counts[False][k] / n:>18.0f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
