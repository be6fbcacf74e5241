"""Harmonics are not modes (diagnostics/harmonics.py and its use in ModalMonitor).

Independent systems built here with scipy (not the project's simulators): a 3-storey
shear frame (equal storeys, modes 2.0, 5.6, 8.1 Hz, modal damping) sampled at 200 Hz,
driven by white forces at every floor, accelerations measured with 5 % noise, plus
sines whose Welch peak (1024 lines) is a given multiple of the strongest modal peak.
"""
import re

import numpy as np
import pytest
from scipy import signal

from diagnostics.detector import OK
from diagnostics.harmonics import (NULL_MAX_SEGMENTS, SHARE_MIN, envelope_statistics,
                                   null_share_threshold)
from diagnostics.monitor import ModalMonitor, MonitorConfig

FS = 200.0
WINDOW_S = 40.0


def frame_response(duration_s, zeta=0.02, sines=(), seed=1):
    """Accelerations (n, 3) of the frame; ``zeta`` one ratio or one per mode; ``sines``
    (frequency Hz, peak ratio) pairs. Returns (samples, natural frequencies Hz)."""
    w1 = 2 * np.pi * 2.0 / 0.445              # first mode of equal storeys at 0.445·√(k/m)
    K = w1 ** 2 * np.array([[2, -1, 0], [-1, 2, -1], [0, -1, 1]], float)
    wn2, phi = np.linalg.eigh(K)
    wn = np.sqrt(wn2)
    C = phi @ np.diag(2 * np.broadcast_to(zeta, 3) * wn) @ phi.T    # unit masses
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-K, -C]])
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    sysd = signal.cont2discrete((A, B, np.hstack([-K, -C]), np.eye(3)), 1 / FS)
    rng = np.random.default_rng(seed)
    n = int(duration_s * FS)
    _, y, _ = signal.dlsim(sysd[:4] + (1 / FS,), rng.standard_normal((n, 3)))
    peak = signal.welch(y, FS, nperseg=1024, axis=0)[1].max()     # the modes' alone
    for f_hz, ratio in sines:
        y = add_sine(y, FS, f_hz, ratio, [0.5, 0.8, 1.0], rng.uniform(0, 2 * np.pi), peak)
    y = y + 0.05 * y.std(axis=0) * rng.standard_normal(y.shape)
    return y, wn / (2 * np.pi)


def add_sine(y, fs, f_hz, ratio, shape, phase_rad=0.0, peak=None):
    """y plus a sine of ``f_hz`` over the channels in ``shape`` whose Welch peak (1024
    lines) is ``ratio`` times ``peak`` (default: y's strongest)."""
    s = np.sin(2 * np.pi * f_hz * np.arange(len(y)) / fs + phase_rad)[:, None] * shape
    if peak is None:
        peak = signal.welch(y, fs, nperseg=1024, axis=0)[1].max()
    return y + s * np.sqrt(ratio * peak / signal.welch(s, fs, nperseg=1024, axis=0)[1].max())


def monitor_run(y, window_s=WINDOW_S, **cfg):
    """Feed y in 1 s blocks to an output-only monitor; (monitor, WindowResults)."""
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=FS, window_s=window_s, **cfg))
    res = []
    for k in range(0, len(y), int(FS)):
        res += mon.add(y[k:k + int(FS)])
    return mon, res


def baseline_hz(mon):
    return sorted(t.baseline_hz for t in mon.tracker.tracks if not t.is_new)


def test_envelope_statistics_sine_vs_gaussian():
    """Segment powers of a sine are constant (kurtosis 1.5, share 1); of a Gaussian line
    exponential (kurtosis 3, share 0); the null quantile falls with the segments."""
    rng = np.random.default_rng(0)

    def stats(p):
        w = np.ones(len(p))
        return envelope_statistics(np.sum(p), np.sum(p * p), np.sum(np.diff(p) ** 2),
                                   np.sum(w), np.sum(w * w), len(p) - 1.0)
    k_sine, a_sine, n_sine = stats(1.0 + 0.01 * rng.standard_normal(400))
    k_rand, a_rand, _ = stats(rng.exponential(size=4000))
    assert abs(k_sine - 1.5) < 0.01 and a_sine > 0.99 and n_sine > 200
    assert abs(k_rand - 3.0) < 0.3 and abs(a_rand) < 0.2
    # the quantile falls with the segments; from NULL_MAX_SEGMENTS on it is held there,
    # where it is about the SHARE_MIN floor that rules beyond
    assert null_share_threshold(4) > null_share_threshold(8) > null_share_threshold(15)
    assert null_share_threshold(400) == null_share_threshold(NULL_MAX_SEGMENTS)
    assert abs(null_share_threshold(NULL_MAX_SEGMENTS) - SHARE_MIN) < 0.05


def test_null_thresholds_from_shared_draws_match_a_draw_of_their_own():
    # every n's quantile comes from the first n of one set of draws: against an
    # independent simulation of n powers (another seed) they agree within the Monte Carlo
    # scatter of a 1e-3 quantile from 20000 draws (the two differed by < 0.02)
    rng = np.random.default_rng(7)
    for n in (3, 6, 9, 12):
        p = rng.exponential(size=(20000, n))
        share = 2.0 - np.mean(p * p, axis=1) / np.mean(p, axis=1) ** 2
        for alpha in (1e-3, 0.05):
            own = float(np.quantile(share, 1.0 - alpha))
            assert abs(null_share_threshold(n, alpha) - own) < 0.04, (n, alpha, own)


@pytest.fixture(scope='module')
def frame_with_sine():
    y, fn = frame_response(400.0, sines=[(8.0, 10.0)], seed=1)
    return monitor_run(y) + (fn,)


def test_strong_sine_is_a_harmonic_never_a_mode(frame_with_sine):
    """An 8 Hz sine 10x the modal peaks, 1.2 % below the third mode: reported as a harmonic
    in every window after the first, never a mode; the three modes are the baseline's
    (within 2 %) and tracked; the healthy stream never leaves OK."""
    mon, res, fn = frame_with_sine
    assert len(res) > 30
    for r in res[1:]:
        lines = [h.freq_hz for h in r.harmonics]
        assert any(abs(f - 8.0) < 0.1 for f in lines), (r.index, lines)
        assert all(h.kind == 'harmonic' and h.kurtosis < 1.8 for h in r.harmonics)
        # no mode of the window is the line's undamped pole
        assert not any(abs(m.freq_hz - 8.0) < 0.05 and m.damping_ratio < 0.003
                       for m in r.modes), r.modes
    base = baseline_hz(mon)
    assert len(base) == 3 and all(abs(b - f) < 0.02 * f for b, f in zip(base, fn)), (base, fn)
    warn = sum(r.level != OK or r.blind is not None for r in res)
    assert warn == 0, [(r.index, r.level, r.blind) for r in res if r.level != OK or r.blind]
    tracked = [r for r in res if r.report.baseline_ready]
    for f in fn:    # each mode seen in most windows, its median within 2 %; the 2 Hz
        #             mode (80 cycles a window) reads ~1 % high and scatters ~1 % with or
        #             without the sine, so single windows get 3 %
        seen = np.array([t.freq_hz for r in tracked for t in r.report.modes
                         if abs(t.baseline_hz - f) < 0.03 * f and np.isfinite(t.freq_hz)])
        assert len(seen) >= 0.7 * len(tracked), (f, len(seen), len(tracked))
        assert np.mean(np.abs(seen - f) < 0.03 * f) >= 0.95, (f, seen)
        assert abs(np.median(seen) - f) < 0.02 * f, (f, seen)
    rows = res[-1].harmonic_rows()
    assert rows[0]['kind'] == 'harmonic' and rows[0]['amplitude'] > 0
    assert 'harmonic' in res[-1].harmonic_words()


def test_lightly_damped_random_mode_is_not_a_harmonic():
    """No sine: the third mode at 0.5 % damping (an envelope decaying over 4 s, longer than
    a segment) must not be called a harmonic; the three modes are the baseline's."""
    y, fn = frame_response(400.0, zeta=[0.02, 0.02, 0.005], seed=2)
    mon, res = monitor_run(y)
    false_calls = sum(len(r.harmonics) for r in res)
    print(f'false harmonic calls: {false_calls} in {len(res)} windows')
    assert false_calls <= 1
    base = baseline_hz(mon)
    assert len(base) == 3 and all(abs(b - f) < 0.02 * f for b, f in zip(base, fn)), (base, fn)


def test_two_sines_both_harmonics_and_known_order():
    """Two sines (3.5 Hz between modes 1 and 2, 12 Hz above the modes): both harmonics in
    every window after the first, the modes still the baseline's; a known order given at
    12 Hz is named on its line."""
    y, fn = frame_response(300.0, sines=[(3.5, 5.0), (12.0, 10.0)], seed=3)
    mon, res = monitor_run(y, harmonic_orders_hz=[12.0])
    for r in res[1:]:
        lines = sorted(h.freq_hz for h in r.harmonics)
        assert len(lines) == 2 and abs(lines[0] - 3.5) < 0.1 and abs(lines[1] - 12.0) < 0.1, \
            (r.index, lines)
        assert [h.order_hz for h in r.harmonics] == [None, 12.0]
    base = baseline_hz(mon)
    assert len(base) == 3 and all(abs(b - f) < 0.02 * f for b, f in zip(base, fn)), (base, fn)
    assert all(r.level == OK for r in res)


# streams at a multiple of real time: on the real-time worker (test/conftest.py)
@pytest.mark.xdist_group('real_time')
def test_node_reports_a_harmonic_and_stays_ok(node_process, ros_node):
    """The diagnostics node over DDS, self-configured, fed JointState: a 3-joint scipy
    chain (modes 14/40/57 Hz, 500 Hz) plus a 25 Hz sine 10x its modal peaks. The status
    lists the line as a harmonic (KeyValues and message), never as a mode, and stays OK."""
    from chain_support import chain, simulate_chain
    from test_diagnostics_node import EPOCH, self_configured_joint_state_node
    fs = 500.0
    joints = ['hip', 'knee', 'ankle']
    M, K, C, f_true = chain(3, 4e4)
    _, data = simulate_chain(M, K, C, fs, 40.0, seed=21)
    data = add_sine(data, fs, 25.0, 10.0, [1.0, 0.7, 0.4])
    diag, watcher, th, stop = self_configured_joint_state_node(
        node_process, ros_node, joints, '/frame/joint_states', fs, data)
    try:
        st = watcher.wait(lambda s: s[0] == 'OK' and 'modes at baseline' in s[1]
                          and float(s[2].get('window_end_s', 0)) >= EPOCH + 30.0, 90)
        assert st, (watcher.last(), diag.output()[-3000:])
        kv = st[2]
        assert int(kv['harmonic_count']) == 1, kv
        assert kv['harmonic_1_kind'] == 'harmonic'
        assert abs(float(kv['harmonic_1_frequency_hz']) - 25.0) < 0.2
        assert float(kv['harmonic_1_amplitude']) > 0
        said = re.search(r'harmonic\(s\) at ([\d.]+) Hz \(not modes\)', st[1])
        assert said and abs(float(said.group(1)) - 25.0) < 0.2, st[1]
        modes = [float(kv[k]) for k in kv if k.startswith('mode_') and k.endswith('_hz')
                 and k.count('_') == 2]
        assert modes and not any(abs(f - 25.0) < 1.0 for f in modes), modes
        done = [s for s in watcher.since(0.0) if 'learning' not in s[1] and s[0] != 'STALE']
        assert done and all(s[0] == 'OK' for s in done), [s[:2] for s in done if s[0] != 'OK']
    finally:
        stop.set()
        th.join(5)
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-6000:])
    assert diag.alive()


def test_analyze_json_lists_the_harmonic_in_every_window(tmp_path, capsys):
    """`cm_sim analyze --json` of a CSV of the frame with the 8 Hz sine: every window
    carries its harmonics list (kind, frequency_hz, amplitude), never the line as a mode."""
    import json

    from condition_monitoring_sim.cli import main
    y, _ = frame_response(120.0, sines=[(8.0, 10.0)], seed=4)
    path = tmp_path / 'frame.csv'
    np.savetxt(path, np.column_stack([np.arange(len(y)) / FS, y]), delimiter=',',
               header='time,floor_1,floor_2,floor_3', comments='')
    assert main(['analyze', str(path), '--time-channel', 'time', '--input-channel', '',
                 '--window-s', str(WINDOW_S), '--json']) == 0
    windows = [json.loads(line) for line in capsys.readouterr().out.splitlines()
               if line.startswith('{"t_end_s"')]
    assert len(windows) > 5
    for w in windows[1:]:
        assert [h['kind'] for h in w['harmonics']] == ['harmonic'], w['harmonics']
        assert abs(w['harmonics'][0]['frequency_hz'] - 8.0) < 0.1
        assert w['harmonics'][0]['amplitude'] > 0
        assert not any(abs(m['freq_hz'] - 8.0) < 0.05 and m['damping_ratio'] < 0.003
                       for m in w['modes'])
    assert all(w['level'] == 'OK' for w in windows)
