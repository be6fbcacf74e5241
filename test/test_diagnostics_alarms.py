"""Alarms that hold on data the project did not simulate: blind windows are never OK and
say why, a second estimate of a baseline mode is never a new mode, a healthy 2 %-damped
system gives no alarm over a long run, and a stiffness drop is flagged (scipy chains)."""
import numpy as np
import pytest
from chain_support import chain, simulate_chain
from scipy import signal

from diagnostics.detector import OK, WARN
from diagnostics.modal_id import Mode
from diagnostics.monitor import ModalMonitor, MonitorConfig
from diagnostics.tracking import ModeTracker


def _run(mon, data, t0=0.0):
    return mon.add(data, t0)


def test_band_above_nyquist_is_blind():
    mon = ModalMonitor(2, False, MonitorConfig(sample_rate_hz=100.0, window_s=10.0,
                                               band_hz=(50.0, 400.0)))
    assert 'Nyquist' in mon.static_blind_reason()
    y = np.random.default_rng(0).normal(size=(2000, 2))
    res = _run(mon, y)
    assert res and all(r.level >= WARN and 'Nyquist' in r.blind for r in res)


def test_silent_channel_is_blind_and_named():
    M, K, C, _ = chain(3, 4e4)
    _, y = simulate_chain(M, K, C, 500.0, 30.0, seed=1)
    y[:, 1] = 0.25                                        # a sensor stuck at one value
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=500.0, window_s=10.0),
                       channel_names=['hip', 'knee', 'ankle'])
    res = _run(mon, y)
    assert res and all(r.level >= WARN for r in res)
    assert all('knee' in r.blind and 'hip' not in r.blind for r in res)


def test_window_too_short_for_the_lowest_mode_is_blind():
    """A 0.4 Hz mode seen through 10 s windows at 100 Hz: below the derived band, so no
    mode is identified, and the reason names the window."""
    fs = 100.0
    b, a = signal.cont2discrete(([1.0], [1.0, 2 * 0.02 * 2 * np.pi * 0.4, (2 * np.pi * 0.4) ** 2]),
                                1 / fs)[:2]
    u = np.random.default_rng(2).normal(size=int(60 * fs))
    y = signal.lfilter(np.ravel(b), a, u)
    data = np.column_stack([y, y * 0.5 + 1e-3 * np.random.default_rng(3).normal(size=len(y))])
    mon = ModalMonitor(2, False, MonitorConfig(sample_rate_hz=fs, window_s=10.0))
    res = _run(mon, data)
    late = res[12:]                    # blind once it lasts a window's worth of hops
    assert late and all(r.level >= WARN and r.blind for r in late), [r.blind for r in late]
    assert sum('lengthen window_s' in r.blind for r in late) >= 0.8 * len(late)


def test_no_mode_in_white_noise_is_blind():
    y = np.random.default_rng(4).normal(size=(30000, 3))
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=1000.0, window_s=5.0))
    res = _run(mon, y)
    late = res[12:]
    # a chance 'stable' noise pole can pass for a mode in a window or two
    assert late and sum(r.level >= WARN and bool(r.blind) for r in late) >= 0.8 * len(late), \
        [(r.blind, [m.freq_hz for m in r.modes]) for r in late]


def test_baseline_with_fewer_modes_than_before_is_blind():
    fs = 500.0
    M, K, C, f_true = chain(3, 4e4)
    _, y = simulate_chain(M, K, C, fs, 30.0, seed=5)
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, window_s=10.0))
    res = _run(mon, y)
    assert res[-1].report.baseline_ready and len(res[-1].report.modes) == 3
    assert res[-1].level == OK and res[-1].blind is None
    mon.reset_baseline()
    # the sensors now only see the lowest mode (the others drowned by a low-pass)
    bf, af = signal.butter(8, 25.0, fs=fs)
    _, y2 = simulate_chain(M, K, C, fs, 30.0, seed=6, noise_rel=0.0)
    y2 = signal.lfilter(bf, af, y2, axis=0)
    y2 += 1e-3 * y2.std(axis=0) * np.random.default_rng(7).normal(size=y2.shape)
    res = _run(mon, y2, 30.0)
    ready = [r for r in res if r.report.baseline_ready]
    assert ready and all(r.level >= WARN and r.blind for r in ready), [r.blind for r in ready]
    assert sum('previous one had 3' in r.blind for r in ready) >= 0.5 * len(ready)


def _mode(f, shape):
    return Mode(f, 0.01, np.asarray(shape, float))


def test_second_estimate_of_a_baseline_mode_is_not_new():
    """The fleet's gb6 case: a baseline mode at 249.900 Hz and, in the same windows, a
    second estimate of it at 249.898 Hz (the other member of a repeated pair, another
    shape) must not become a 'new mode'; a real new mode (240 Hz) still does."""
    rng = np.random.default_rng(0)
    s1, s2, s3 = rng.normal(size=(3, 4))
    tr = ModeTracker(baseline_windows=3)
    for _ in range(3):
        tr.update([_mode(150.0, s1), _mode(249.900, s2)])
    assert tr.baseline_ready
    for _ in range(6):
        rep = tr.update([_mode(150.0, s1), _mode(249.900, s2), _mode(249.898, s3)])
        assert not rep.new_modes
    for _ in range(3):
        rep = tr.update([_mode(150.0, s1), _mode(249.900, s2), _mode(240.0, s3)])
    assert [round(t.freq_hz) for t in rep.new_modes] == [240]


def test_mode_seen_rarely_while_learning_comes_back_as_itself():
    rng = np.random.default_rng(1)
    s1, s2 = rng.normal(size=(2, 4))
    tr = ModeTracker(baseline_windows=5)
    for w in range(5):                       # 180 Hz seen in 2 of 5 learning windows
        tr.update([_mode(150.0, s1)] + ([_mode(180.0, s2)] if w < 2 else []))
    assert [round(t.baseline_hz) for t in tr.tracks] == [150]
    for _ in range(4):
        rep = tr.update([_mode(150.0, s1), _mode(180.05, s2)])
    assert not rep.new_modes
    assert [round(t.baseline_hz) for t in rep.modes] == [150, 180]


@pytest.mark.parametrize('seed', [11, 12])
def test_healthy_2_percent_damped_long_run_no_alarm_then_stiffness_drop_flagged(seed):
    """Five minutes of a healthy 2 %-damped chain (short 10 s windows, output-only SSI,
    5 % sensor noise, default settings): no window leaves OK. Then the first spring loses
    20 % (lowest mode -6 %): WARN or ERROR within 30 s."""
    fs = 200.0
    M, K, C, f_true = chain(3, 1e4)
    _, y = simulate_chain(M, K, C, fs, 300.0, seed=seed)
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, window_s=10.0))
    res = _run(mon, y)
    ready = [r for r in res if r.report.baseline_ready]
    assert len(ready) > 200
    assert sum(r.level != OK for r in res) == 0, [(r.t_end_s, r.blind) for r in res if r.level]
    base = np.array([t.baseline_hz for t in ready[-1].report.modes if not t.is_new])
    assert len(base) >= 2 and all(np.min(np.abs(f_true - f)) / f < 0.03 for f in base)
    M2, K2, C2, f_weak = chain(3, 1e4, stiffness_factor=0.8)
    _, y2 = simulate_chain(M2, K2, C2, fs, 40.0, seed=seed + 100)
    after = _run(mon, y2, 300.0)
    flagged = [r for r in after if r.level >= WARN and r.blind is None]
    assert flagged and flagged[0].t_end_s - 300.0 < 30.0
