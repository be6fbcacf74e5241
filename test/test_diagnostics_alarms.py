"""Alarms that hold on data the project did not simulate: blind windows are never OK and
say why, a second estimate of a baseline mode is never a new mode, a healthy 2 %-damped
system gives no alarm over a long run, and a stiffness drop is flagged (scipy chains)."""
import numpy as np
import pytest
from chain_support import chain, simulate_chain
from scipy import signal

from diagnostics.detector import ERROR, OK, WARN
from diagnostics.modal_id import Mode
from diagnostics.monitor import ModalMonitor, MonitorConfig
from diagnostics.tracking import ModeTracker, TrackedMode


def _run(mon, data, t0=0.0):
    return mon.add(data, t0)


def test_band_above_nyquist_is_blind():
    mon = ModalMonitor(2, False, MonitorConfig(sample_rate_hz=100.0, window_s=10.0,
                                               band_hz=(50.0, 400.0)))
    assert 'Nyquist' in mon.static_blind_reason()
    y = np.random.default_rng(0).normal(size=(2000, 2))
    res = _run(mon, y)
    assert res and all(r.level >= WARN and 'Nyquist' in r.blind for r in res)


def test_silent_channel_is_named_and_set_aside():
    """A sensor stuck at one value is a sensor fault named in every window (sensor
    health), left out of the identification; two of three channels remain, so the
    monitor is not blind, and never reads the fault as a stiffness change."""
    M, K, C, _ = chain(3, 4e4)
    _, y = simulate_chain(M, K, C, 500.0, 30.0, seed=1)
    y[:, 1] = 0.25                                        # a sensor stuck at one value
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=500.0, window_s=10.0),
                       channel_names=['hip', 'knee', 'ankle'])
    res = _run(mon, y)
    assert res and all(any('knee: constant' in f for f in r.sensor_faults)
                       and not any('hip' in f or 'ankle' in f for f in r.sensor_faults)
                       for r in res), [r.sensor_faults for r in res]
    assert all(r.blind is None and r.level < ERROR for r in res), \
        [(r.level, r.blind) for r in res]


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
    # hops judged after the baseline: fitted, or steady (short window only, steady_hops)
    assert len(ready) + mon.hops_steady > 200 and mon.hops_steady > 0
    assert sum(r.level != OK for r in res) == 0, [(r.t_end_s, r.blind) for r in res if r.level]
    base = np.array([t.baseline_hz for t in ready[-1].report.modes if not t.is_new])
    assert len(base) >= 2 and all(np.min(np.abs(f_true - f)) / f < 0.03 for f in base)
    M2, K2, C2, f_weak = chain(3, 1e4, stiffness_factor=0.8)
    _, y2 = simulate_chain(M2, K2, C2, fs, 40.0, seed=seed + 100)
    after = _run(mon, y2, 300.0)
    flagged = [r for r in after if r.level >= WARN and r.blind is None]
    assert flagged and flagged[0].t_end_s - 300.0 < 30.0


def _overlapping_windows(rng, n, hops_per_window, f_hz, sigma_hz):
    """n window estimates of one mode whose windows overlap: each the mean of the last
    ``hops_per_window`` hops' white errors, scaled to a window scatter ``sigma_hz``."""
    r = hops_per_window
    white = rng.normal(size=n + r - 1)
    return f_hz + sigma_hz * np.sqrt(r) * np.convolve(white, np.ones(r) / r, 'valid')


def test_prediction_interval_holds_alpha_on_a_baseline_of_overlapping_windows():
    """A baseline of 6 windows at a hop of a tenth of the window holds 1.5 independent
    windows: its mean errs by σ/√1.5, the same for every later window, and its sample
    std comes from 0.5 degrees of freedom. A healthy window (independent of the
    baseline's data) must exceed the threshold at most at the rate alpha; the z-test on
    √(s_b² + σ_w²) alone, which leaves the baseline's own error out, does not hold it
    (so this test can fail)."""
    from diagnostics.tracking import t_quantile
    rng = np.random.default_rng(3)
    alpha, r, nb, sigma = 2e-2, 10, 6, 0.05
    trials, hits, naive = 5000, 0, 0
    for _ in range(trials):
        est = _overlapping_windows(rng, nb + r, r, 100.0, sigma)
        tr = ModeTracker(baseline_windows=nb, hops_per_window=r)
        for f in est[:nb]:
            m = _mode(f, [1.0, 0.5])
            m.freq_std_hz = sigma
            tr.update([m])
        (t,) = tr.tracks
        assert t.baseline_n == nb and t.baseline_n_eff == pytest.approx(1.5)
        assert t.baseline_freq_std_hz == pytest.approx(sigma)
        t.freq_hz, t.freq_std_hz = est[-1], sigma        # a window r hops later
        d = abs(t.freq_hz - t.baseline_hz)
        hits += d > t.significance_threshold_hz(alpha, 0.0)
        naive += d > t_quantile(alpha, float('inf')) * np.hypot(t.baseline_std_hz, sigma)
    assert hits / trials <= alpha, hits / trials
    assert naive / trials > 2 * alpha, naive / trials


def test_threshold_is_the_z_test_when_nothing_is_estimated_from_few_windows():
    """A model baseline (no learnt scatter) leaves the window's uncertainty and the floor:
    the normal quantile on √(floor² + σ_w²). A learnt scatter above the floor from 1.5
    independent windows dominates the variance: few effective degrees of freedom and a
    larger quantile than the normal one."""
    from scipy.stats import norm
    m = TrackedMode(0, 100.0, 100.1, 0.02, freq_std_hz=0.05)
    z = norm.ppf(1 - 1e-3 / 2)
    assert m.significance_threshold_hz(1e-3, 0.02) == pytest.approx(z * np.hypot(0.02, 0.05))
    m.baseline_n, m.baseline_n_eff, m.baseline_freq_std_hz = 6, 1.5, 0.05
    m.baseline_std_hz = 0.2
    u = m.shift_std_hz(0.02)
    assert u == pytest.approx(np.sqrt(0.2 ** 2 + 0.05 ** 2 + (0.2 ** 2 + 0.05 ** 2) / 1.5))
    assert m.significance_threshold_hz(1e-3, 0.02) > 3 * z * u
