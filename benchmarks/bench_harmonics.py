"""Harmonics are not modes: the recogniser on the scipy 3-storey frame (no ROS).

    .venv/bin/python benchmarks/bench_harmonics.py              # 400 s per case (~2 min on 2 cores)
    .venv/bin/python benchmarks/bench_harmonics.py --seconds 200

Cases (test/test_diagnostics_harmonics.frame_response: modes 2.0/5.6/8.1 Hz, 200 Hz,
output-only SSI, 40 s windows unless --window-s): no sine; a 0.5 %-damped third mode and
no sine; an 8 Hz sine 10x the modal peaks; sines at 3.5 Hz (5x) and 12 Hz (10x).
Printed per case: windows, windows with a harmonic, harmonic calls away from any sine
(false), non-OK windows, the baseline's frequencies, CPU ms per analysed window.
"""
import argparse
import os
import sys
import time

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..')
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, 'test'))

from diagnostics.detector import OK  # noqa: E402
from test_diagnostics_harmonics import baseline_hz, frame_response, monitor_run  # noqa: E402

CASES = [('no sine', dict()),
         ('zeta3 0.5 %, no sine', dict(zeta=[0.02, 0.02, 0.005])),
         ('8 Hz sine 10x', dict(sines=[(8.0, 10.0)])),
         ('3.5 Hz 5x + 12 Hz 10x', dict(sines=[(3.5, 5.0), (12.0, 10.0)]))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=400.0, help='stream per case (s)')
    ap.add_argument('--window-s', type=float, default=40.0, help='analysis window (s)')
    a = ap.parse_args(argv)
    hdr = (f"{'case':<24}{'windows':>8}{'with harmonic':>14}{'false calls':>12}"
           f"{'non-OK':>8}{'CPU ms/window':>15}  baseline Hz")
    print(hdr)
    print('-' * len(hdr))
    for name, kw in CASES:
        y, _ = frame_response(a.seconds, seed=1, **kw)
        sines = [f for f, _ in kw.get('sines', [])]
        cpu = time.process_time()
        mon, res = monitor_run(y, window_s=a.window_s)
        cpu = time.process_time() - cpu
        with_h = sum(bool(r.harmonics) for r in res)
        false = sum(1 for r in res for h in r.harmonics
                    if not any(abs(h.freq_hz - f) < 0.2 for f in sines))
        bad = sum(r.level != OK or r.blind is not None for r in res)
        base = ' '.join(f'{f:.3f}' for f in baseline_hz(mon))
        print(f'{name:<24}{len(res):>8}{with_h:>14}{false:>12}{bad:>8}'
              f'{1e3 * cpu / max(1, len(res)):>15.1f}  {base}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
