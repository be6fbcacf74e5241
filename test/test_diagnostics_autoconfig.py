"""Self-configuration of the diagnostics from the stream (monitor.derive_settings) and
identification on systems built here with scipy, independent of the gearbox model:
spring-mass chains at several sample rates, output-only and input-output."""
import numpy as np
import pytest
from chain_support import chain, simulate_chain

from diagnostics.monitor import ModalMonitor, MonitorConfig, derive_settings


def test_rule_covers_50_hz_to_20_khz_and_explicit_values_override():
    for fs in (50.0, 100.0, 1000.0, 5000.0, 10000.0, 20000.0):
        for window_s in (10.0, 60.0):
            for l in (1, 5, 20):
                v, derived = derive_settings(fs, window_s, l)
                lo, hi = v['band_hz']
                assert hi == pytest.approx(0.4 * fs)
                assert 0 < lo < hi
                assert lo >= 10.0 / window_s - 1e-12          # 10 cycles in a window
                assert 64 <= v['nperseg'] <= fs * window_s and v['nperseg'] & (v['nperseg'] - 1) == 0
                assert v['ssi_block_rows'] * l <= 180 or v['ssi_block_rows'] == 8
                assert v['hop_s'] > 0 and v['fast_window_s'] <= window_s
                assert set(derived) >= {'nperseg', 'band_hz', 'hop_s'}
    # the gearbox's own settings come out of the rule at 5 kHz, 10 s
    v, _ = derive_settings(5000.0, 10.0, 5, method='frf')
    assert v['nperseg'] == 8192 and v['hop_s'] == 1.0 and v['fast_window_s'] == 2.5
    # 100 Hz, 60 s: the lowest mode of a tall building (0.5 Hz) is inside the band
    v, _ = derive_settings(100.0, 60.0, 5)
    assert v['band_hz'][0] < 0.8 and v['nperseg'] == 1024
    v, derived = derive_settings(100.0, 60.0, 5, given={'nperseg': 2048, 'band_hz': (1, 9)})
    assert v['nperseg'] == 2048 and v['band_hz'] == (1.0, 9.0)
    assert 'nperseg' not in derived and 'band_hz' not in derived
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=100.0, window_s=60.0, hop_s=3.0))
    assert mon.cfg.hop_s == 3.0 and 'hop_s' not in mon.cfg.derived
    assert 'band' in mon.cfg.summary() and mon.cfg.as_values()['config_nperseg'] == 1024


@pytest.mark.parametrize('fs, k, window_s, method', [
    (100.0, 400.0, 60.0, 'ssi'), (1000.0, 4e4, 10.0, 'ssi'), (1000.0, 4e5, 10.0, 'frf'),
    (10000.0, 4e6, 10.0, 'frf')])
def test_chain_modes_found_at_several_sample_rates(fs, k, window_s, method):
    """A 3-mass chain (modes from 1.4 % to 18 % of fs): every mode is found in most
    windows (frequency within 3 standard uncertainties of one window, at least 1 %;
    damping within a factor 2 of 2 %), default settings. The relative uncertainty of a
    window's frequency is sqrt(zeta / (2 f T)) (monitor.window_uncertainty_hz): 1.1 % for
    the 1.4 Hz mode in 60 s, so a fixed 1 % would judge the estimator below its own noise."""
    M, K, C, f_true = chain(3, k_top_n_m=k)
    assert 0.01 * fs < f_true[0] and f_true[-1] < 0.2 * fs
    u, y = simulate_chain(M, K, C, fs, 2 * window_s, seed=3,
                          force_at=0 if method == 'frf' else None)
    data = y if method == 'ssi' else np.column_stack([u[:, 0], y])
    mon = ModalMonitor(3, method == 'frf', MonitorConfig(sample_rate_hz=fs, window_s=window_s))
    res = mon.add(data, 0.0)
    assert res
    hits = 0
    for r in res[-5:]:
        f = np.array([m.freq_hz for m in r.modes])
        z = np.array([m.damping_ratio for m in r.modes])
        for ft in f_true:
            tol = max(0.01, 3.0 * np.sqrt(0.02 / (2.0 * ft * window_s)))
            if len(f) and np.min(np.abs(f - ft)) / ft < tol:
                hits += 1
                zk = z[np.argmin(np.abs(f - ft))]
                assert 0.01 < zk < 0.04, (ft, zk)
    assert hits >= 0.8 * 5 * len(f_true), [[m.freq_hz for m in r.modes] for r in res[-5:]]


def test_two_modes_two_percent_apart_are_found_as_two():
    """Two 2 %-damped modes 2 % apart (70 and 71.4 Hz: their half-power bands overlap by
    half) with different shapes, seen by 6 sensors, output only at 1 kHz: each window's
    SSI fit tells them apart, so both are reported (not merged as two estimates of one
    mode), in most windows, and the healthy stream raises no alarm. The system: a 3-DOF
    modal model (random orthonormal shapes, scipy.signal via simulate_chain) observed
    through a random 6 x 3 sensor matrix."""
    rng = np.random.default_rng(11)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    w = 2 * np.pi * np.array([25.0, 70.0, 71.4])
    K = q @ np.diag(w ** 2) @ q.T
    C = q @ np.diag(2 * 0.02 * w) @ q.T
    _, x = simulate_chain(np.eye(3), K, C, 1000.0, 150.0, seed=5, noise_rel=0.0)
    y = x @ rng.normal(size=(6, 3)).T
    y += 0.1 * y.std(axis=0) * rng.normal(size=y.shape)
    # every hop's long window fitted (steady_hops 1): the claim is about each fit
    mon = ModalMonitor(6, False, MonitorConfig(sample_rate_hz=1000.0, window_s=30.0,
                                               steady_hops=1))
    res = [r for r in mon.add(y, 0.0) if r.report.baseline_ready]
    assert len(res) > 20
    both = 0
    for r in res:
        f = np.array([m.freq_hz for m in r.modes])
        both += all(len(f) and np.min(np.abs(f - ft)) / ft < 0.006 for ft in (70.0, 71.4))
    assert both >= 0.8 * len(res), [[round(m.freq_hz, 2) for m in r.modes] for r in res[:5]]
    assert all(r.level == 0 for r in res), [(r.t_end_s, r.level) for r in res if r.level]
