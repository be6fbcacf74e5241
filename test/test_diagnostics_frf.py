"""Input-output identification with several measured inputs (CrossSpectra.frf, LSCF on
every input→response FRF), on scipy spring-mass chains independent of the gearbox model:
the FRF matrix against the exact discrete-time FRF, the modes against scipy.linalg.eigh,
and inputs that are partly coherent with each other (where single-input ratios fail)."""
import numpy as np
import pytest
from chain_support import chain, discrete_frf, simulate_chain

from diagnostics.detector import OK
from diagnostics.frf import CrossSpectrumAccumulator
from diagnostics.modal_id import identify_frf
from diagnostics.monitor import ModalMonitor, MonitorConfig


def _two_input_chain(fs, duration_s, seed, mix=0.0):
    """Forces at masses 0 and 2, both measured; with ``mix`` the second force holds that
    share of the first (the inputs are coherent with each other)."""
    M, K, C, f_true = chain(3, k_top_n_m=4e4)
    rng = np.random.default_rng(seed)
    n = int(duration_s * fs)
    u = rng.normal(size=(n, 2))
    u[:, 1] = mix * u[:, 0] + np.sqrt(1 - mix ** 2) * u[:, 1]
    from scipy import signal
    nd = M.shape[0]
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((nd, nd)), np.eye(nd)], [-Minv @ K, -Minv @ C]])
    B = np.vstack([np.zeros((nd, nd)), Minv])[:, [0, 2]]
    Cd = np.hstack([np.eye(nd), np.zeros((nd, nd))])
    Ad, Bd, *_ = signal.cont2discrete((A, B, Cd, np.zeros((nd, 2))), 1 / fs)
    y = signal.dlsim((Ad, Bd, Cd, np.zeros((nd, 2)), 1 / fs), u)[1]
    y = y + 0.05 * y.std(axis=0) * rng.normal(size=y.shape)
    return (M, K, C, f_true), u, y


@pytest.mark.parametrize('mix', [0.0, 0.6])
def test_multi_input_h1_matches_the_exact_frf(mix):
    fs = 1000.0
    (M, K, C, f_true), u, y = _two_input_chain(fs, 120.0, seed=5, mix=mix)
    acc = CrossSpectrumAccumulator(5, fs, 1024, 0.5, max_segments=400)
    acc.add(np.column_stack([u, y]))
    cs = acc.spectra(0)
    band = (cs.freqs_hz > 5) & (cs.freqs_hz < 150)
    H, coh = cs.frf([0, 1], [2, 3, 4], np.flatnonzero(band))
    H_true = discrete_frf(M, K, C, fs, cs.freqs_hz[band], [0, 2])
    assert H.shape == H_true.shape == (band.sum(), 3, 2)
    # outside the resonance peaks (where a Welch segment's resolution biases the estimate:
    # lines farther than 3 half-power bandwidths and 3 lines from every mode), within
    # a few per cent, every input->response entry
    f = cs.freqs_hz[band]
    df = f[1] - f[0]
    away = np.all(np.abs(f[:, None] - f_true[None]) > np.maximum(3 * 0.04 * f_true, 3 * df),
                  axis=1)
    # and where the response is measured above its sensor noise: multiple coherence
    # >= 0.95 and the entry within 40 dB of its peak (a far mass's FRF falls as 1/w^6)
    mag = np.abs(H_true[away])
    seen = (coh[away][:, :, None] >= 0.95) & (mag >= 0.01 * np.abs(H_true).max(axis=0))
    rel = (np.abs(H[away] - H_true[away]) / mag)[seen]
    assert seen.sum() > 100
    assert np.median(rel) < 0.05 and np.percentile(rel, 90) < 0.15, np.percentile(rel, [50, 90])
    assert np.all((coh >= 0) & (coh <= 1))
    if mix:
        # one input at a time, the ratio G_yx/G_xx carries the other input's share: wrong
        single = cs.G[band][:, [2, 3, 4], 0] / cs.G[band][:, 0, 0].real[:, None]
        err1 = (np.abs(single[away] - H_true[away][:, :, 0]) / mag[:, :, 0])[seen[:, :, 0]]
        assert np.median(err1) > 3 * np.median(rel)


@pytest.mark.parametrize('mix', [0.0, 0.6])
def test_two_measured_inputs_identify_every_mode(mix):
    """Modes 14/40/57 Hz (2 %), 30 s windows at 1 kHz, default settings: each mode within
    1 % in most of the last 10 windows, few extra modes, damping near 2 %."""
    fs = 1000.0
    (M, K, C, f_true), u, y = _two_input_chain(fs, 120.0, seed=6, mix=mix)
    mon = ModalMonitor(3, 2, MonitorConfig(sample_rate_hz=fs, window_s=30.0))
    assert mon.method == 'frf' and mon.inp == [0, 1] and mon.outs == [2, 3, 4]
    res = mon.add(np.column_stack([u, y]), 0.0)
    assert len(res) >= 10
    hits, extra = 0, 0
    for r in res[-10:]:
        f = np.array([m.freq_hz for m in r.modes])
        z = np.array([m.damping_ratio for m in r.modes])
        for ft in f_true:
            k = int(np.argmin(np.abs(f - ft))) if len(f) else None
            if k is not None and abs(f[k] - ft) / ft < 0.01:
                hits += 1
                assert 0.01 < z[k] < 0.04, (ft, f, z)
        extra += sum(np.min(np.abs(f_true - x)) / x >= 0.01 for x in f)
        # every mode has a shape over the 3 responses and an uncertainty
        assert all(m.shape.shape == (3,) and np.isfinite(m.freq_std_hz) for m in r.modes)
    assert hits >= 0.8 * 10 * len(f_true) and extra <= 3, (hits, extra)
    assert mon.channel_name(1) == 'input 2' and mon.channel_name(2) == 'response 1'


def test_input_count_refused_when_not_a_count():
    with pytest.raises(ValueError, match='number of inputs'):
        ModalMonitor(3, 1.5)
    with pytest.raises(ValueError, match='number of inputs'):
        ModalMonitor(3, -1)


def test_short_healthy_frf_streams_give_no_false_alarms_and_calibrated_uncertainty():
    """Healthy 100 s input-output streams (1 and 2 measured inputs, 12 seeds each, 30 s
    windows, self-configured): at most one alarm over the ~24 streams (the design rate,
    < 2e-3 per window, allows ~1.3; before the FRF's leakage term entered freq_std,
    seed 8 of the two-input chain alone went WARN on a ~1 % 'shift' of the 14 Hz mode),
    and each window's freq_std covers the real window-to-window scatter of the lowest,
    narrowest mode: the std of (f - mean over the seeds) / freq_std, same window across
    seeds, is near 1 (it was 1.4-1.9)."""
    M, K, C, f_true = chain(3, k_top_n_m=4e4)
    fs = 1000.0
    windows = alarms = 0
    est = {}
    for n_in, at in ((1, [0]), (2, [0, 2])):
        for seed in range(12):
            u, y = simulate_chain(M, K, C, fs, 100.0, seed, force_at=at)
            mon = ModalMonitor(3, n_in, MonitorConfig(sample_rate_hz=fs, window_s=30.0))
            res = mon.add(np.column_stack([u, y]), 0.0)
            ready = [r for r in res if r.report.baseline_ready]
            windows += len(ready)
            alarms += sum(1 for a, b in zip([None] + ready[:-1], ready)
                          if b.level != OK and (a is None or a.level == OK))
            for r in res:
                for m in r.modes:
                    if abs(m.freq_hz - f_true[0]) < 0.03 * f_true[0]:
                        est.setdefault((n_in, r.index), []).append((m.freq_hz, m.freq_std_hz))
    assert windows >= 24 * 15 and alarms <= 1, (windows, alarms)
    z = []
    for v in est.values():
        if len(v) >= 6:
            v = np.array(v)
            z += list((v[:, 0] - v[:, 0].mean()) / v[:, 1] * np.sqrt(len(v) / (len(v) - 1)))
    assert len(z) > 200
    assert 0.7 < np.std(z) < 1.3, np.std(z)


def test_a_band_of_fewer_lines_than_the_coherence_smoothing_is_fitted_not_an_error():
    """A short window's band around one low tracked mode can hold fewer than the 5 lines
    the coherence is smoothed over. A 100 Hz scipy chain with modes at 0.71, 1.98 and
    2.87 Hz (only the top one inside the derived band) tracked one mode, and its short
    band (±1.5 gates, ~2 lines of 0.78 Hz) raised IndexError at 110 s (the node then
    dropped its monitor and relearned)."""
    M, K, C, f_true = chain(3, k_top_n_m=100.0)
    fs = 100.0
    u, y = simulate_chain(M, K, C, fs, 120.0, 3, force_at=0)
    mon = ModalMonitor(3, True, MonitorConfig(sample_rate_hz=fs))
    data = np.column_stack([u, y])
    res = []
    for i in range(0, len(data), 25):
        res += mon.add(data[i:i + 25])
    assert mon.tracker.baseline_ready and len(res) > 50
    # the same fit directly: 2, 3 and 4 lines of a window's spectra
    cs = mon.acc.spectra(0, mon.acc.n_segments)
    df = cs.freqs_hz[1] - cs.freqs_hz[0]
    for lines in (2, 3, 4):
        band = (2.5 * df + 1e-9, (2.5 + lines - 1) * df + 1e-6)
        modes, _ = identify_frf(cs, 0, [1, 2, 3], band)
        assert isinstance(modes, list)


def test_accumulators_share_one_read_only_window_and_lag_taper():
    """The window and its lag taper are made once per shape (a fleet builds its monitors
    together) and shared, so they are read-only; the taper is Σ w[n] w[n+τ] / Σ w²,
    here summed directly, zero beyond the segment."""
    import scipy.signal
    a = CrossSpectrumAccumulator(3, 1000.0, nperseg=64, window='hann', nfft=128)
    b = CrossSpectrumAccumulator(2, 500.0, nperseg=64, window='hann', nfft=128)
    assert a.window is b.window and a.lag_window is b.lag_window
    w = scipy.signal.get_window('hann', 64)
    assert np.array_equal(a.window, w)
    want = [np.dot(w[:64 - k], w[k:]) / np.dot(w, w) for k in range(64)] + [0.0] * 64
    assert np.allclose(a.lag_window, want, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError):
        a.window *= 2.0
    with pytest.raises(ValueError):
        a.lag_window[0] = 0.0
    c = CrossSpectrumAccumulator(3, 1000.0, nperseg=64, window='boxcar', nfft=128)
    assert np.array_equal(c.window, np.ones(64)) and c.lag_window[63] == pytest.approx(1 / 64)


def _lscf_poles_direct(f, H, W, n, f_max):
    """Order-``n`` LSCF poles from the normal equations formed explicitly (Guillaume et al.
    2003): X_o = w Ω^r, Y_o = −w H Ω^r (r = 0..n), M = Σ_o T_o − S_oᵀ R_o⁻¹ S_o with
    R, S, T the real parts of XᴴX, XᴴY, YᴴY; α_n = 1."""
    dt = 1.0 / (2.0 * f_max)
    om = np.exp(1j * 2 * np.pi * f * dt)[:, None] ** np.arange(n + 1)
    M = np.zeros((n + 1, n + 1))
    for o in range(H.shape[1]):
        X = W[:, o, None] * om
        Y = -(W[:, o] * H[:, o])[:, None] * om
        R, S, T = ((a.conj().T @ b).real for a, b in ((X, X), (X, Y), (Y, Y)))
        M += T - S.T @ np.linalg.solve(R, S)
    a = np.linalg.solve(M[:n, :n], -M[:n, n])
    z = np.roots(np.concatenate([[1.0], a[::-1]]))
    z = z[(np.abs(z) < 1) & (z.imag > 0)]
    return np.log(z) / dt


def test_lscf_poles_equal_the_explicit_normal_equations_with_a_cold_and_a_warm_cache():
    """lscf_poles forms every order's normal equations from one set of Toeplitz lag sums and
    keeps its basis per frequency grid between calls: on two grids of the same length (a
    cache keyed on the length alone would mix them up) its poles of a noisy two-mode FRF
    are those of the explicit normal equations of each order, and a second call (warm
    cache) returns the same poles bit for bit."""
    from diagnostics import modal_id
    rng = np.random.default_rng(3)
    orders = list(range(4, 21, 2))
    for lo in (40.0, 55.0):
        f = np.linspace(lo, lo + 160.0, 140)
        poles = [(-0.01 * 2 * np.pi * f0 + 2j * np.pi * f0, r) for f0, r in
                 ((lo + 50.0, 1.0), (lo + 110.0, 0.6))]
        jw = 2j * np.pi * f[:, None]
        shapes = np.array([[1.0, 0.5, -0.3], [0.4, -1.0, 0.8]])
        H = sum(r * s[None, :] / (jw - p) + r * s[None, :] / (jw - np.conj(p))
                for (p, r), s in zip(poles, shapes))
        H = H + 0.01 * np.abs(H).mean() * (rng.normal(size=H.shape) + 1j * rng.normal(size=H.shape))
        W = np.ones(H.shape) / np.sqrt(np.mean(np.abs(H) ** 2, axis=0))
        modal_id._lscf_basis_cache.clear()
        cold = modal_id.lscf_poles(f, H, W, orders, f[-1])
        warm = modal_id.lscf_poles(f, H, W, orders, f[-1])
        assert all(np.array_equal(a, b) for a, b in zip(cold, warm))
        for n, got in zip(orders, cold):
            want = _lscf_poles_direct(f, H, W, n, f[-1])
            assert len(got) == len(want)
            # within 1e-4 of |λ|: the explicit R⁻¹ is the worse conditioned, its poles
            # left those of lscf_poles by up to 3e-6 at order 20 (1e-14 at order 4)
            for p in want:
                assert np.min(np.abs(got - p)) <= 1e-4 * abs(p)
        # the structural poles themselves (the higher orders fit the noise beside them)
        fz, _ = modal_id.poles_to_modal(cold[-1])
        for p, _ in poles:
            assert np.min(np.abs(fz - abs(p) / (2 * np.pi))) < 0.5
