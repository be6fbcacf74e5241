"""The sequential test (diagnostics.sequential) on series it did not make: Gaussian iid
and AR(1) series from numpy. Its false-alarm rate against the stated ARL, its delay
against Lorden's bound, its latch and its baseline."""
import numpy as np
import pytest

from diagnostics.sequential import (ARM_WINDOWS, CLEAR_WINDOWS, FALSE_ALARM_WINDOWS,
                                    QUARANTINE_WINDOWS,
                                    REFERENCES_SIGMA, SequentialShiftTest, chart_thresholds,
                                    cusum_step, ideal_delay_windows, siegmund_arl)


def run_lengths(rng, arl, n_runs, n_steps, rho=0.0, weight=1.0, shift=0.0, n_series=1):
    """Steps until the multi-chart CUSUM of ``n_series`` series (thresholds as the test
    sets them) first alarms, for n_runs parallel AR(1) streams of unit variance (NaN: no
    alarm in n_steps)."""
    h = chart_thresholds(arl, n_series)[:, None, None]
    k = np.asarray(REFERENCES_SIGMA)[:, None, None]
    pos = np.zeros((len(REFERENCES_SIGMA), n_series, n_runs))
    neg = np.zeros_like(pos)
    rl = np.full(n_runs, np.nan)
    e = rng.normal(size=(n_series, n_runs))
    for n in range(n_steps):
        e = rho * e + np.sqrt(1.0 - rho * rho) * rng.normal(size=e.shape)
        pos, neg = cusum_step(pos, neg, e + shift, k, weight)
        hit = np.any(pos >= h, axis=(0, 1)) | np.any(neg >= h, axis=(0, 1))
        rl[hit & np.isnan(rl)] = n + 1
    return rl


def test_siegmund_arl_matches_a_single_chart():
    # one chart, no Bonferroni: Siegmund's ARL against the simulated mean run length
    rng = np.random.default_rng(3)
    k, h = 0.5, 4.0
    pos = np.zeros(4000)
    rl = np.full(4000, np.nan)
    for n in range(6000):
        pos = np.maximum(0.0, pos + rng.normal(size=pos.size) - k)
        rl[(pos >= h) & np.isnan(rl)] = n + 1
    assert not np.isnan(rl).any()
    assert 0.8 < np.mean(rl) / siegmund_arl(h, k) < 1.25


@pytest.mark.parametrize('n_series', [1, 4])
def test_false_alarm_rate_iid(n_series):
    rng = np.random.default_rng(10 + n_series)
    arl = 200.0
    rl = run_lengths(rng, arl, 1500, 5000, n_series=n_series)
    assert np.isnan(rl).mean() < 0.02
    measured = np.nanmean(rl)
    # at least as strict as stated (the union bound and the overshoot are conservative)
    assert 0.7 * arl < measured < 4.0 * arl, measured


def test_false_alarm_rate_ar1_counts_independent_windows():
    # overlapping windows: AR(1) with ρ = 0.8, m = (1 + ρ)/(1 − ρ) = 9 steps per
    # independent window; each step weighs 1/m, the ARL is counted in independent windows
    rng = np.random.default_rng(7)
    rho, arl = 0.8, 100.0
    m = (1 + rho) / (1 - rho)
    rl = run_lengths(rng, arl, 1000, 20000, rho=rho, weight=1.0 / m) / m
    assert np.isnan(rl).mean() < 0.02
    assert 0.7 * arl < np.nanmean(rl) < 5.0 * arl, np.nanmean(rl)
    # unweighted, the same series would alarm far too often: the weights matter
    fast = run_lengths(rng, arl, 1000, 20000, rho=rho) / m
    assert np.nanmean(fast) < 0.5 * arl


@pytest.mark.parametrize('shift_sigma', [1.0, 2.0, 5.0])
def test_delay_against_lordens_bound(shift_sigma):
    rng = np.random.default_rng(int(shift_sigma * 10))
    rl = run_lengths(rng, FALSE_ALARM_WINDOWS, 1000, 400, shift=shift_sigma)
    assert not np.isnan(rl).any()
    ideal = ideal_delay_windows(shift_sigma, FALSE_ALARM_WINDOWS)
    assert 0.5 * ideal < np.mean(rl) <= 2.0 * ideal, (np.mean(rl), ideal)


def _learnt(rng, n_windows, f_hz=20.0, sigma_hz=0.1, **kw):
    test = SequentialShiftTest(**kw)
    for _ in range(n_windows):
        out = test.update({0: f_hz + sigma_hz * rng.normal()})
    return test, out


def test_arms_after_the_baseline_and_its_error():
    rng = np.random.default_rng(1)
    test, out = _learnt(rng, int(ARM_WINDOWS))     # judged before it is learnt
    assert not out[0]['armed'] and not np.isfinite(out[0]['z'])
    out = test.update({0: 20.0})
    assert out[0]['armed'] and np.isfinite(out[0]['z'])
    test, out = _learnt(rng, 400)
    o = out[0]
    # before this window, and armed: the last QUARANTINE_WINDOWS wait to be learnt
    assert o['n_eff'] == pytest.approx(399 - QUARANTINE_WINDOWS, abs=1)
    assert 0.08 < o['sigma'] < 0.12
    assert o['baseline'] == pytest.approx(20.0, abs=4 * 0.1 / np.sqrt(400))
    assert o['baseline_se'] == pytest.approx(o['sigma'] / np.sqrt(o['n_eff']))


def test_latch_holds_a_lasting_shift_then_clears_on_return_and_on_reset():
    rng = np.random.default_rng(2)
    sig = 0.1
    test, _ = _learnt(rng, 300, sigma_hz=sig)
    base = test.series[0].mean
    flagged = None
    for n in range(400):             # a 1.5 σ_w shift that lasts
        out = test.update({0: 20.0 + 1.5 * sig + sig * rng.normal()})
        if out[0]['alarm'] and flagged is None:
            flagged = n
        if flagged is not None:
            assert out[0]['alarm'], n    # never lets go while the shift is there
    assert flagged is not None and flagged < 3 * ideal_delay_windows(1.5, FALSE_ALARM_WINDOWS)
    # frozen once a chart passed FREEZE_FRACTION of its threshold, and the change's
    # first windows were still in quarantine: none of them is learnt
    assert abs(test.series[0].mean - base) < 0.01 * sig
    assert out[0]['statistic'] > 1.0
    cleared = None
    for n in range(400):             # back to the baseline
        out = test.update({0: 20.0 + sig * rng.normal()})
        if not out[0]['alarm']:
            cleared = n
            break
    assert cleared is not None and CLEAR_WINDOWS <= cleared < 5 * CLEAR_WINDOWS, cleared
    for _ in range(100):
        out = test.update({0: 20.0 + 1.5 * sig + sig * rng.normal()})
    assert out[0]['alarm']
    test.reset()
    out = test.update({0: 20.0 + 1.5 * sig})
    assert not out[0]['alarm'] and not out[0]['armed']


def test_healthy_series_keeps_learning_up_to_the_cap_without_alarm():
    rng = np.random.default_rng(4)
    test = SequentialShiftTest(cap_windows=200)
    alarms = 0
    for _ in range(2000):     # 10 weights of 0.3: 600 windows, three times the cap
        v = {0: 10.0 + 0.05 * rng.normal(), 1: 30.0 + 0.2 * rng.normal()}
        v['common'] = test.common_percent(v)
        out = test.update(v, weight=0.3)
        alarms += any(o['alarm'] for o in out.values())
    assert alarms == 0
    assert test.series[0].n_eff == pytest.approx(200, abs=0.31)
    assert out['common']['armed']


def test_common_shift_pools_the_modes():
    # a shift of every mode by 0.7 σ each: the pooled series sees it first
    rng = np.random.default_rng(5)
    test = SequentialShiftTest()
    sig = [0.02, 0.06, 0.1]
    f = [10.0, 30.0, 50.0]
    for n in range(500):
        d = 0.0 if n < 200 else -0.007
        v = {i: f[i] * (1 + d) + sig[i] * rng.normal() for i in range(3)}
        v['common'] = test.common_percent(v)
        out = test.update(v)
        if out['common']['alarm']:
            break
    assert out['common']['alarm'] and n < 300
    assert out['common']['shift'] == pytest.approx(-0.7, abs=0.5)


def test_monitor_flags_a_lasting_half_percent_shift_and_holds_it():
    """A 3-mass chain built with scipy (1 % damped, 7-29 Hz, output-only SSI at 200 Hz,
    default 10 s windows, the test armed after 20 healthy windows instead of 30 to keep
    the stream short): seven healthy minutes, no window leaves OK; then every spring loses 1 % (every mode −0.5 %, about 1-1.5
    window scatters each, below warn_shift_percent: no window alone flags it). The
    sequential test flags a persistent shift and holds it to the end."""
    import sys
    sys.path.insert(0, __file__.rsplit('/', 1)[0])
    from chain_support import chain, simulate_chain
    from diagnostics.detector import OK, WARN
    from diagnostics.monitor import ModalMonitor, MonitorConfig
    fs, onset_s = 200.0, 420.0
    M, K, C, f0 = chain(3, 1e4, zeta=0.01)
    M2, K2, C2, f1 = chain(3, 1e4 * 0.995 ** 2, zeta=0.01)
    assert np.allclose(f1 / f0, 0.995)
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, sequential_arm_windows=20))
    res = []
    for seed, t0, dur in ((21, 0.0, onset_s), (121, onset_s, 300.0)):
        y = simulate_chain(*(M, K, C) if t0 == 0 else (M2, K2, C2), fs, dur, seed=seed)[1]
        for i in range(0, len(y), 100):
            res += mon.add(y[i:i + 100], t0 + i / fs)
    healthy = [r for r in res if r.t_end_s <= onset_s]
    armed = [r for r in healthy if r.sequential and r.sequential['common']['armed']]
    assert len(armed) >= 40
    assert all(r.level == OK for r in healthy), [(r.t_end_s, r.level) for r in healthy
                                                  if r.level]
    after = [r for r in res if r.t_end_s > onset_s + 10.0]
    assert all(r.severity == 0.0 for r in after)      # the per-window path sees nothing
    first = next((i for i, r in enumerate(after) if r.level >= WARN), None)
    assert first is not None and after[first].t_end_s - onset_s < 250.0
    assert all(r.level >= WARN for r in after[first:])
    rows = after[-1].mode_rows()
    assert any(row['message'].startswith('persistent shift') for row in rows)
    # the common shift against the sequential baseline, averaged over the shifted windows
    common = [r.sequential['common']['shift'] for r in after]
    assert -0.9 < np.nanmean(common) < -0.1
