"""Diagnostics core (no ROS): FRF estimates against scipy.signal, modal identification of
known synthetic systems, tracking through a drift, detector without flapping, and the
streaming monitor on a step change."""
import numpy as np
import pytest
from scipy import signal

from diagnostics import synthetic
from diagnostics.detector import ERROR, OK, WARN, LevelDetector
from diagnostics.frf import CrossSpectra, CrossSpectrumAccumulator
from diagnostics.modal_id import Mode, identify_frf, identify_ssi, mac
from diagnostics.monitor import ModalMonitor, MonitorConfig
from diagnostics.tracking import ModeTracker

FS = 2000.0


def _filter_data(n, seed=0, in_noise=0.0, out_noise=0.0):
    rng = np.random.default_rng(seed)
    b, a = signal.butter(4, [100, 300], btype='bandpass', fs=FS)
    x = rng.normal(size=n)
    y = signal.lfilter(b, a, x)
    xm = x + in_noise * rng.normal(size=n)
    ym = y + out_noise * rng.normal(size=n)
    return (b, a), np.column_stack([xm, ym])


def test_spectra_equal_scipy_csd_full_and_sliding():
    _, data = _filter_data(40000)
    acc = CrossSpectrumAccumulator(2, FS, nperseg=1024, overlap=0.5, max_segments=40)
    for k in range(0, len(data), 777):            # odd block sizes: segments span blocks
        acc.add(data[k:k + 777])
    assert acc.n_segments == (40000 - 1024) // 512 + 1
    # full record is older than max_segments: compare the last 30 segments instead
    start = acc.n_segments - 30
    cs = acc.spectra(start)
    s0 = start * 512
    s1 = (acc.n_segments - 1) * 512 + 1024
    # scipy: Pxy = conj(X) Y, i.e. our G[y, x] = Y conj(X)
    f, pxy = signal.csd(data[s0:s1, 0], data[s0:s1, 1], fs=FS, nperseg=1024, noverlap=512)
    # single-precision prefix sums (frf.CrossSpectrumAccumulator): ~1e-7 relative
    np.testing.assert_allclose(cs.G[:, 1, 0], pxy, rtol=1e-5, atol=1e-6 * np.abs(pxy).max())
    f, pxx = signal.welch(data[s0:s1, 0], fs=FS, nperseg=1024, noverlap=512)
    np.testing.assert_allclose(cs.G[:, 0, 0].real, pxx, rtol=1e-5)
    assert cs.n_avg == 30
    with pytest.raises(ValueError):
        acc.add(np.zeros((10, 3)))


def test_unwritten_ring_slots_are_never_read():
    """The ring of prefix sums is not zeroed when made (a host building 50 monitors
    faulted ~8 MB each in at once): only its base row is. Slots poisoned with NaN before
    any data, and again after a reset, must never reach a window: every window, up to the
    oldest reachable segment and across re-basings, equals scipy's CSD."""
    _, data = _filter_data(130 * 256 + 256, seed=7)
    acc = CrossSpectrumAccumulator(2, FS, nperseg=512, overlap=0.5, max_segments=40)
    for rnd in range(2):
        acc._cum[1:] = np.nan
        checked = 0
        for k in range(0, len(data), 900):
            acc.add(data[k:k + 900])
            n = acc.n_segments
            for start in {acc.oldest_available(), max(0, n - 3)}:
                if n - start < 2:
                    continue
                s0, s1 = start * 256, (n - 1) * 256 + 512
                _, pxy = signal.csd(data[s0:s1, 0], data[s0:s1, 1], fs=FS, nperseg=512,
                                    noverlap=256)
                g = acc.spectra(start).G[:, 1, 0]
                np.testing.assert_allclose(g, pxy, rtol=1e-4, atol=1e-5 * np.abs(pxy).max())
                checked += 1
        assert acc.n_segments > 3 * acc.max_segments and checked > 60
        acc.reset()


def test_single_precision_sums_hold_over_long_streams_and_any_unit():
    """The accumulator's prefix sums are single precision, re-based every max_segments
    segments and kept in units of the first segment: after 1200 segments (30 re-basings)
    a 20-segment window still equals scipy's Welch/CSD to 1e-5, and data in units 1e-25
    or 1e+25 times larger give the same spectra times the unit squared (float32 alone
    would underflow / overflow there)."""
    _, data = _filter_data(1200 * 256 + 256, seed=4)
    for unit in (1.0, 1e-25, 1e25):
        acc = CrossSpectrumAccumulator(2, FS, nperseg=512, overlap=0.5, max_segments=40)
        for k in range(0, len(data), 1000):
            acc.add(unit * data[k:k + 1000])
        start = acc.n_segments - 20
        cs = acc.spectra(start)
        s0, s1 = start * 256, (acc.n_segments - 1) * 256 + 512
        _, pxy = signal.csd(data[s0:s1, 0], data[s0:s1, 1], fs=FS, nperseg=512, noverlap=256)
        _, pxx = signal.welch(data[s0:s1, 0], fs=FS, nperseg=512, noverlap=256)
        np.testing.assert_allclose(cs.G[:, 1, 0] / unit ** 2, pxy, rtol=1e-5,
                                   atol=1e-6 * np.abs(pxy).max())
        np.testing.assert_allclose(cs.G[:, 0, 0].real / unit ** 2, pxx, rtol=1e-5)
    # a jump of 1e20 in amplitude after the first segments overflows the sums: refused,
    # and the windows already summed stay as they were
    acc = CrossSpectrumAccumulator(2, FS, nperseg=512, overlap=0.5, max_segments=40)
    acc.add(data[:5000])
    before = acc.spectra(0).G.copy()
    with pytest.raises(ValueError, match='overflow'):
        acc.add(1e20 * data[5000:6000])
    np.testing.assert_array_equal(acc.spectra(0).G, before)
    # an overflowing first segment sets no unit: the data after it are summed as usual
    acc = CrossSpectrumAccumulator(2, FS, nperseg=512, overlap=0.5, max_segments=40)
    acc.add(data[:2000])
    ref = acc.spectra(0).G
    acc = CrossSpectrumAccumulator(2, FS, nperseg=512, overlap=0.5, max_segments=40)
    with pytest.raises(ValueError, match='overflow'):
        acc.add(1e300 * data[:2000])
    acc.add(data[:2000])
    np.testing.assert_allclose(acc.spectra(0).G, ref, rtol=1e-6)


def test_band_spectra_are_the_lines_of_the_full_ones():
    """spectra(band_hz=...) forms only the lines of a band (what a fit of part of the band
    needs): exactly those lines of the full spectra; correlations refuse such spectra."""
    _, data = _filter_data(40000, seed=5)
    acc = CrossSpectrumAccumulator(2, FS, nperseg=1024, overlap=0.5, max_segments=40)
    acc.add(data)
    full, part = acc.spectra(10), acc.spectra(10, band_hz=(100.0, 300.0))
    keep = (full.freqs_hz >= part.freqs_hz[0]) & (full.freqs_hz <= part.freqs_hz[-1])
    assert part.freqs_hz[0] <= 100.0 + FS / 1024 and part.freqs_hz[-1] >= 300.0
    np.testing.assert_array_equal(part.freqs_hz, full.freqs_hz[keep])
    np.testing.assert_allclose(part.G, full.G[keep], rtol=1e-12, atol=0)
    assert part.n_avg == full.n_avg
    with pytest.raises(ValueError, match='from 0 Hz'):
        part.correlation([0, 1], 8, 1)


def test_spectra_read_from_the_triangle_equal_the_full_matrix():
    """The accumulator's spectra keep the upper triangle and form G only when it is read;
    every element, FRF (one and two inputs), coherence and correlation read from the
    triangle equals the same read from the full Hermitian matrix."""
    rng = np.random.default_rng(7)
    data = signal.lfilter([1.0], [1.0, -0.9], rng.normal(size=(30000, 4)), axis=0)
    data[:, 1:] += 0.5 * data[:, :1]                      # coherent with the first
    acc = CrossSpectrumAccumulator(4, FS, nperseg=512, overlap=0.5, max_segments=200)
    acc.add(data)
    packed = acc.spectra(0)
    dense = CrossSpectra(packed.freqs_hz, packed.G.copy(), packed.n_avg, packed.nfft,
                         packed.sample_rate_hz, packed.lag_window)
    fresh = acc.spectra(0)                                # G never formed
    G = dense.G
    # Hermitian off the diagonal (float32 products leave the diagonal ~1e-9 imaginary)
    off = ~np.eye(4, dtype=bool)
    np.testing.assert_array_equal(G[:, off], np.conj(G.transpose(0, 2, 1))[:, off])
    bins = np.arange(3, 200, 7)
    for rows, cols in (([0], [0]), ([1, 2, 3], [0]), ([0], [3, 1]), ([2, 0], [1, 3, 2])):
        np.testing.assert_array_equal(fresh.entries(rows, cols, bins),
                                      G[bins][:, rows][:, :, cols])
    for inps in ([0], [0, 2]):
        outs = [k for k in range(4) if k not in inps]
        for a, b in zip(fresh.frf(inps, outs, bins), dense.frf(inps, outs, bins)):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
    np.testing.assert_allclose(fresh.coherence(0, [1, 2]), dense.coherence(0, [1, 2]),
                               rtol=1e-12)
    np.testing.assert_allclose(fresh.h2(0, [3]), dense.h2(0, [3]), rtol=1e-12)
    for a, b in zip(fresh.correlation([1, 2, 3], 9, 2), dense.correlation([1, 2, 3], 9, 2)):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * np.max(np.abs(a)))


def test_h1_of_known_filter_and_h2_unbiased_by_input_noise():
    (b, a), data = _filter_data(200000, seed=1, out_noise=0.05)
    acc = CrossSpectrumAccumulator(2, FS, nperseg=1024, overlap=0.5, max_segments=400)
    acc.add(data)
    cs = acc.spectra(0)
    _, h_true = signal.freqz(b, a, worN=cs.freqs_hz, fs=FS)
    band = (cs.freqs_hz > 120) & (cs.freqs_hz < 280)
    h1 = cs.h1(0, [1])[:, 0]
    assert np.max(np.abs(h1[band] - h_true[band]) / np.abs(h_true[band])) < 0.03
    assert np.min(cs.coherence(0, [1])[band, 0]) > 0.9
    # Input noise: H1 drops by Sxx/(Sxx+Snn) = 1/1.25, H2 stays unbiased.
    (b, a), data = _filter_data(200000, seed=2, in_noise=0.5)
    acc.reset()
    acc.add(data)
    cs = acc.spectra(0)
    r1 = np.abs(cs.h1(0, [1])[band, 0]) / np.abs(h_true[band])
    r2 = np.abs(cs.h2(0, [1])[band, 0]) / np.abs(h_true[band])
    assert abs(np.median(r1) - 0.8) < 0.02
    assert abs(np.median(r2) - 1.0) < 0.02


def _identify(freqs, method, duration_s=20.0, noise=0.02, seed=0, fs=5000.0):
    u, y, shapes = synthetic.simulate(freqs, duration_s, fs, gamma_per_s=10.0, n_out=4,
                                      noise_rel=noise, seed=seed)
    acc = CrossSpectrumAccumulator(5, fs, nperseg=8192, overlap=0.5, max_frequency_hz=700,
                                   max_segments=100)
    acc.add(np.column_stack([u, y]))
    cs = acc.spectra(0)
    band = (0.3 * min(freqs), 1.6 * max(freqs))
    if method == 'frf':
        modes, diagram = identify_frf(cs, 0, [1, 2, 3, 4], band)
    else:
        modes, diagram = identify_ssi(cs, [1, 2, 3, 4], band)
    return modes, shapes, diagram


@pytest.mark.parametrize('method', ['frf', 'ssi'])
def test_single_mode_recovered(method):
    modes, shapes, diagram = _identify([120.0], method)
    assert len(modes) == 1, modes
    m = modes[0]
    assert abs(m.freq_hz - 120.0) / 120.0 < 0.003
    zeta = 10.0 / (2 * np.pi * 120.0)
    assert abs(m.damping_ratio - zeta) / zeta < 0.25
    assert mac(m.shape, shapes[:, 0]) > 0.98
    assert len(diagram.orders) > 5 and any(s.any() for s in diagram.stable)


@pytest.mark.parametrize('method', ['frf', 'ssi'])
def test_two_close_modes_recovered_with_shapes(method):
    freqs = [151.3, 167.4]
    modes, shapes, _ = _identify(freqs, method, seed=3)
    assert len(modes) == 2, modes
    tol = 0.001 if method == 'frf' else 0.005
    for m, f, k in zip(sorted(modes, key=lambda m: m.freq_hz), freqs, range(2)):
        assert abs(m.freq_hz - f) / f < tol
        assert mac(m.shape, shapes[:, k]) > 0.95
    # No mode from pure noise: a third, spurious one would have failed len() above.


def test_tracking_keeps_identities_through_drift_and_crossing():
    rng = np.random.default_rng(4)
    sa = np.array([1.0, 0.5, -0.3, 0.1])   # mode A's shape
    sb = np.array([0.1, -0.6, 0.2, 1.0])   # mode B's shape (MAC with A small)
    assert mac(sa, sb) < 0.2
    tr = ModeTracker(baseline_windows=3, max_missed=5)
    n = 60
    for w in range(n):
        fa = 100.0 * (1 - 0.10 * w / (n - 1))     # A drifts down 10 %, crossing B at 95 Hz
        modes = [Mode(fa * (1 + 2e-4 * rng.normal()), 0.01, sa + 0.02 * rng.normal(size=4)),
                 Mode(95.0 * (1 + 2e-4 * rng.normal()), 0.01, sb + 0.02 * rng.normal(size=4))]
        if w % 7 == 3:
            modes = modes[:1]                       # B missed now and then
        if w % 5 == 2 and w > 3:
            modes.append(Mode(rng.uniform(60, 80), 0.05, rng.normal(size=4)))  # spurious
        rng.shuffle(modes)
        rep = tr.update(modes)
    a = min(rep.modes, key=lambda t: t.baseline_hz if not t.is_new else 1e9)
    by_base = {round(t.baseline_hz): t for t in rep.modes if not t.is_new}
    assert set(by_base) == {95, 100}
    assert abs(by_base[100].freq_hz - 90.0) < 0.2
    assert abs(by_base[100].shift_percent + 10.0) < 0.2
    assert abs(by_base[100].stiffness_ratio - 0.81) < 0.005
    assert abs(by_base[95].freq_hz - 95.0) < 0.2
    assert mac(by_base[100].subspace[:, 0], sa) > 0.95
    assert a is not None


def test_new_mode_reported_and_model_baseline():
    sa, sb = np.array([1.0, 0.2, 0.1]), np.array([0.0, 1.0, -1.0])
    tr = ModeTracker(baseline_hz=[167.4, 249.9], new_mode_windows=3)
    for w in range(3):
        rep = tr.update([Mode(167.0, 0.01, sa), Mode(249.0, 0.01, sb)])
    assert rep.baseline_ready and not rep.new_modes
    assert abs(rep.modes[0].shift_percent - 100 * (167.0 - 167.4) / 167.4) < 1e-9
    split = Mode(140.0, 0.01, np.array([0.1, 1.0, 1.0]))
    for w in range(3):
        rep = tr.update([Mode(166.0, 0.01, sa), Mode(248.0, 0.01, sb), split])
        if w < 2:
            assert not rep.new_modes
    assert [round(t.freq_hz) for t in rep.new_modes] == [140]
    tr.reset()
    assert tr.baseline_ready and all(np.isnan(t.freq_hz) for t in tr.tracks)


def test_detector_no_flapping_at_threshold():
    rng = np.random.default_rng(5)
    d = LevelDetector(warn_threshold=1.0, error_threshold=5.0, raise_windows=2,
                      clear_windows=3, hysteresis=0.7)
    levels = [d.update(1.0 + 0.1 * rng.normal()) for _ in range(2000)]
    assert d.transitions <= 1 and levels[-1] == WARN
    # Without hysteresis and persistence the same noise would toggle hundreds of times.
    naive = np.diff((1.0 + 0.1 * np.random.default_rng(5).normal(size=2000)) >= 1.0)
    assert np.count_nonzero(naive) > 200
    # Persistence: one spike does not raise; two windows do; clearing needs three low windows.
    d.reset()
    assert d.update(9.0) == OK and d.update(0.0) == OK
    assert d.update(9.0) == OK and d.update(9.0) == ERROR
    assert [d.update(0.1) for _ in range(3)] == [ERROR, ERROR, OK]
    with pytest.raises(ValueError):
        LevelDetector(warn_threshold=5.0, error_threshold=1.0, raise_windows=2,
                      clear_windows=3, hysteresis=0.7)


def test_monitor_flags_step_change_within_5_s():
    fs = 5000.0
    f0 = np.array([151.3, 167.4, 249.9])
    u1, y1, shp = synthetic.simulate(f0, 20, fs, noise_rel=0.05, seed=1)
    u2, y2, _ = synthetic.simulate(f0 * np.sqrt(0.8), 10, fs, noise_rel=0.05, seed=2, shapes=shp)
    data = np.column_stack([np.concatenate([u1, u2]), np.concatenate([y1, y2])])
    mon = ModalMonitor(5, True, MonitorConfig(sample_rate_hz=fs, baseline_windows=3))
    results = []
    for k in range(0, len(data), 250):
        results += mon.add(data[k:k + 250], k / fs)
    before = [r for r in results if r.t_end_s < 20.0]
    assert before and all(r.level == OK for r in before)
    assert all(abs(m.freq_hz - f) / f < 1e-3 for m, f in zip(before[-1].report.modes, f0))
    first_error = next(r for r in results if r.level == ERROR)
    assert first_error.t_end_s - 20.0 < 5.0
    last = results[-1]
    assert abs(last.report.stiffness_ratio_estimate() - 0.8) < 0.005
    assert all(abs(m.shift_percent - 100 * (np.sqrt(0.8) - 1)) < 0.2 for m in last.report.modes)


def _chain_step_data():
    """(fs, [force, 3 responses]): test/chain_support's 3-mass chain at 2 kHz, 60 s healthy,
    then 30 s with its first spring at 0.8."""
    from chain_support import chain, simulate_chain
    fs = 2000.0
    u1, y1 = simulate_chain(*chain(3, 4e6)[:3], fs, 60.0, seed=3, force_at=0)
    u2, y2 = simulate_chain(*chain(3, 4e6, stiffness_factor=0.8)[:3], fs, 30.0, seed=4,
                            force_at=0)
    return fs, np.column_stack([np.concatenate([u1, u2]), np.concatenate([y1, y2])])


def test_steady_hops_fit_the_long_window_less_and_see_a_step_as_soon():
    """A scipy spring-mass chain (test/chain_support: 142/397/574 Hz, 2 % damping, force on
    the first mass measured, 5 % sensor noise, 2 kHz) healthy for 60 s, then its first
    spring at 0.8 (a crack-like step). With the default steady_hops (3), while healthy the long window is fitted at
    about one hop in three; the short window still runs at every hop, so the step is
    flagged at the same hop as by a monitor that fits the long window at every hop
    (steady_hops 1), and every window both fit gives the same modes (same data)."""
    fs, data = _chain_step_data()
    runs = {}
    for k in (1, 3):
        mon = ModalMonitor(3, True, MonitorConfig(sample_rate_hz=fs, steady_hops=k))
        res = []
        for i in range(0, len(data), 50):
            res += mon.add(data[i:i + 50], i / fs)
        runs[k] = (mon, res)
    (every, r1), (steady, r3) = runs[1], runs[3]
    assert every.hops_steady == 0 and steady.hops_steady > 0
    assert all(r.level == OK for r in r1 + r3 if r.t_end_s < 60.0)
    # healthy and baseline learnt: at most ~1 long fit in 2 hops (the ideal is 1 in 3)
    healthy = [r for r in r3 if r.report.baseline_ready and r.t_end_s < 60.0]
    hops = sum(r.report.baseline_ready and r.t_end_s < 60.0 for r in r1)
    assert len(healthy) <= 0.5 * hops, (len(healthy), hops)
    first = [next(r.t_end_s for r in res if r.level == ERROR) for res in (r1, r3)]
    assert first[0] - 60.0 < 5.0 and first[1] == first[0], first
    by_end = {round(r.t_end_s, 6): r for r in r1}
    for r in r3:
        twin = by_end[round(r.t_end_s, 6)]
        assert [m.freq_hz for m in r.modes] == pytest.approx(
            [m.freq_hz for m in twin.modes], rel=1e-9)
    with pytest.raises(ValueError, match='steady_hops'):
        ModalMonitor(3, True, MonitorConfig(sample_rate_hz=fs, steady_hops=0))


def test_hop_phase_moves_the_fits_in_time_and_sees_a_step_as_soon():
    """Monitors of a fleet get the same stream times (gearboxes released together); hop_phase
    spreads their work. On the scipy chain of the test above (step at 60 s): phase p's
    first window ends p hops after phase 0's and every later one frac(p) of a hop after
    one of phase 0's (to a sample), so the whole part moves the steady long fit to
    another hop of the cycle (monitors with phases 0.5 and 1.5 fit the long window at
    different hops while healthy), and every phase stays OK while healthy and flags the
    step within 5 s, no later than two hops after phase 0 does."""
    fs, data = _chain_step_data()
    runs = {}
    for phase in (0.0, 0.5, 1.5, 2.25, 4.5):   # (a fleet spreads them over two cycles)
        mon = ModalMonitor(3, True, MonitorConfig(sample_rate_hz=fs, hop_phase=phase))
        res = []
        for i in range(0, len(data), 50):
            res += mon.add(data[i:i + 50], i / fs)
        runs[phase] = (mon, res)
    mon0, r0 = runs[0.0]
    hop_s = mon0.hop_segments * mon0.acc.step / fs
    first0 = next(r.t_end_s for r in r0 if r.level == ERROR)
    assert first0 - 60.0 < 5.0
    for phase, (mon, res) in runs.items():
        assert mon.cfg.as_values()['config_hop_phase'] == phase
        lag = (res[0].t_end_s - r0[0].t_end_s) / hop_s
        assert lag == pytest.approx(phase, abs=1.0 / (mon.acc.step * mon.hop_segments))
        assert all(r.level == OK for r in res if r.t_end_s < 60.0), phase
        first = next(r.t_end_s for r in res if r.level == ERROR)
        assert first - 60.0 < 5.0 and first - first0 <= 2 * hop_s + 1e-9, (phase, first)

    def steady_long_fits(res):      # hops (from phase 0's first) of the healthy long fits
        t0 = r0[0].t_end_s
        return {int((r.t_end_s - t0) / hop_s + 1e-9) for r in res
                if r.report.baseline_ready and 30.0 < r.t_end_s < 60.0}
    a, b = steady_long_fits(runs[0.5][1]), steady_long_fits(runs[1.5][1])
    assert a and b and len(a & b) <= 0.2 * min(len(a), len(b)), (sorted(a), sorted(b))
    # without sample times the left-out part still counts in the windows' times
    untimed = ModalMonitor(3, True, MonitorConfig(sample_rate_hz=fs, hop_phase=2.25))
    ends = [r.t_end_s for i in range(0, 40 * int(fs), 50) for r in untimed.add(data[i:i + 50])]
    timed = [r.t_end_s for r in runs[2.25][1] if r.t_end_s <= ends[-1] + 1e-9]
    assert ends == pytest.approx(timed, abs=1e-9)
    for bad in (-0.1, float('nan'), float('inf')):
        with pytest.raises(ValueError, match='hop_phase'):
            ModalMonitor(3, True, MonitorConfig(sample_rate_hz=fs, hop_phase=bad))


def test_repeated_root_identified_as_a_plane_and_tracked_by_subspace_angle():
    """Two modes at one frequency (the planet pair of ARCHITECTURE §5), excited independently:
    SSI-cov finds one mode of multiplicity 2 whose plane holds both shapes; the tracker
    links any combination of the pair by the subspace MAC, not a fixed vector."""
    from diagnostics.modal_id import subspace_mac
    fs = 2000.0
    s1 = np.array([1.0, -1.0, 0.0, 0.5])
    s2 = np.array([0.0, 1.0, -1.0, 0.3])
    s3 = np.ones(4)
    y = sum(synthetic.simulate([f], 60, fs, n_out=4, seed=k, shapes=s[:, None])[1]
            for k, (f, s) in enumerate([(150.0, s1), (150.0, s2), (230.0, s3)]))
    y = y + 0.02 * y.std(0) * np.random.default_rng(0).normal(size=y.shape)
    acc = CrossSpectrumAccumulator(4, fs, 2048, 0.0, max_frequency_hz=600, max_segments=100,
                                   window='boxcar', nfft=4096)
    acc.add(y)
    modes, _ = identify_ssi(acc.spectra(0), [0, 1, 2, 3], (50, 400))
    assert [m.multiplicity for m in modes] == [2, 1], modes
    pair = modes[0]
    assert abs(pair.freq_hz - 150.0) < 0.3
    assert subspace_mac(pair.subspace, s1) > 0.99 and subspace_mac(pair.subspace, s2) > 0.99
    assert subspace_mac(pair.subspace, s3) < 0.5
    tr = ModeTracker(baseline_windows=2, min_mac=0.9)
    rng = np.random.default_rng(1)
    for w in range(12):
        c = rng.normal(size=2)
        mix = c[0] * s1 + c[1] * s2                  # whatever basis the window picked
        f = 150.0 + 0.01 * rng.normal()
        # first the pair as identified (plane), then single vectors of it, as a window in
        # which only one combination of the pair is resolved reports it
        m = Mode(f, 0.01, pair.shape, 2, 10, pair.subspace) if w < 2 else Mode(f, 0.01, mix)
        rep = tr.update([m, Mode(230.0, 0.01, s3)])
        if w >= 2:
            assert not rep.unlinked and not rep.new_modes
    assert mac(s1, s2) < 0.9                          # a single fixed vector would not link
    assert [round(t.freq_hz) for t in rep.modes] == [150, 230]


def test_monitor_resumes_after_a_gap_with_its_baseline():
    fs = 5000.0
    u, y, _ = synthetic.simulate([151.3, 167.4, 249.9], 40, fs, noise_rel=0.05, seed=7)
    data = np.column_stack([u, y])
    mon = ModalMonitor(5, True, MonitorConfig(sample_rate_hz=fs, baseline_windows=3))
    res = []
    for k in range(0, 20 * 5000, 500):
        res += mon.add(data[k:k + 500], k / fs)
    assert res[-1].report.baseline_ready and res[-1].level == OK
    # Samples 20 s .. 22 s lost upstream: the partial segment goes, the windows go on.
    mon.gap()
    after = []
    for k in range(22 * 5000, 30 * 5000, 500):
        after += mon.add(data[k:k + 500], k / fs)
    assert after and after[0].t_end_s - 22.0 < 2.5          # one segment later, not 10 s
    assert all(r.level == OK for r in after)
    # times follow the stamps (the last fitted window: while steady, up to steady_hops - 1
    # hops are judged by the short window alone)
    hop_s = mon.hop_segments * mon.acc.step / fs
    assert -1.0 < 30.0 - after[-1].t_end_s < 1.0 + (mon.cfg.steady_hops - 1) * hop_s
    assert all(abs(m.freq_hz - f) / f < 1e-3
               for m, f in zip(after[-1].report.modes, [151.3, 167.4, 249.9]))
    # A full reset (e.g. new channel layout) drops the data but keeps the baseline.
    n_before = mon.windows_analysed
    mon.reset_stream()
    again = []
    for k in range(30 * 5000, 40 * 5000, 500):
        again += mon.add(data[k:k + 500], k / fs)
    assert again and again[0].t_end_s - 30.0 < 3.0 and mon.windows_analysed > n_before
    assert mon.tracker.baseline_ready and all(r.level == OK for r in again)


def test_overflowing_samples_refused_without_corrupting_the_window():
    acc = CrossSpectrumAccumulator(2, FS, nperseg=256, overlap=0.5, max_segments=40)
    rng = np.random.default_rng(0)
    acc.add(rng.normal(size=(2048, 2)))
    n, before = acc.n_segments, acc.spectra(0).G.copy()
    with pytest.raises(ValueError, match='overflow'):
        acc.add(1e300 * rng.normal(size=(1024, 2)))
    assert acc.n_segments == n
    np.testing.assert_array_equal(acc.spectra(0).G, before)
    acc.add(rng.normal(size=(1024, 2)))
    assert acc.n_segments > n and np.all(np.isfinite(acc.spectra(0).G))


@pytest.mark.parametrize('seed', [21, 22])
def test_gearbox_stream_reports_only_structural_modes(seed):
    """The gearbox stream through the default (derived, 1.8-2000 Hz) LSCF band for 150 s:
    every identified mode lies within 2 % of a flexible mode of the model. The lowest
    sub-band holds only the rigid-body mass line; its fits used to give weak poles at
    10-38 Hz now and then (about 1 window in 40), which modal_dominance drops."""
    from gearbox_sim.simulator import GearboxSimulator
    sim = GearboxSimulator(sample_rate_hz=5000.0, seed=seed, noise_rel=0.05)
    true_hz = sim.true_modes()[0]
    mon = ModalMonitor(5, True, MonitorConfig(steady_hops=1))   # a fit at every hop
    stray, windows = [], 0
    while sim.sim_time_s < 150.0:
        b = sim.step(2500)
        for r in mon.add(b[:, 1:], b[0, 0]):
            windows += 1
            stray += [m.freq_hz for m in r.modes
                      if np.min(np.abs(true_hz - m.freq_hz) / true_hz) > 0.02]
            assert r.level == OK
    assert windows > 100 and not stray, stray


def _stable_direct(poles, shapes, tol_freq=0.005, tol_damping=0.3, tol_mac=0.9,
                   band_hz=(0.0, np.inf), max_damping=0.2, bandwidth_fraction=0.5):
    """The stabilisation rule pole by pole: stable when a pole of the next lower order
    within the band and the damping limit agrees in f and ζ and, with shapes, in MAC, or
    (repeated root) when two or more agree in f and ζ and the pole's shape lies in
    their plane."""
    from diagnostics.modal_id import poles_to_modal, subspace_mac
    fz = [poles_to_modal(p) for p in poles]

    def ok(q, i):
        f, z = fz[q][0][i], fz[q][1][i]
        return band_hz[0] <= f <= band_hz[1] and 0 < z < max_damping
    out = []
    for q in range(len(poles)):
        st = np.zeros(len(poles[q]), bool)
        for i in range(len(poles[q]) if q else 0):
            if not ok(q, i):
                continue
            f, z = fz[q][0][i], fz[q][1][i]
            tol = max(tol_freq, bandwidth_fraction * z)
            near = [j for j in range(len(poles[q - 1])) if ok(q - 1, j)
                    and abs(fz[q - 1][0][j] - f) <= tol * f
                    and abs(fz[q - 1][1][j] - z) <= tol_damping * z]
            if shapes is None:
                st[i] = bool(near)
                continue
            a = shapes[q][:, i]
            st[i] = any(mac(a, shapes[q - 1][:, j]) >= tol_mac for j in near) or (
                len(near) >= 2 and subspace_mac(shapes[q - 1][:, near], a) >= tol_mac)
        out.append(st)
    return out


@pytest.mark.parametrize('with_shapes', [False, True])
def test_stabilise_marks_the_poles_the_rule_marks_one_by_one(with_shapes):
    """stabilise judges every order's poles at once; its flags are those of the rule
    applied pole by pole, on diagrams of three modes (one a repeated root whose shapes
    are other combinations of one plane at each order) drifting with the order, among
    noise poles and poles outside the band or the damping limit."""
    from diagnostics.modal_id import stabilise
    rng = np.random.default_rng(5)
    plane = rng.normal(size=(6, 2)) + 1j * rng.normal(size=(6, 2))
    fixed = rng.normal(size=(6, 2)) + 1j * rng.normal(size=(6, 2))
    poles, shapes = [], []
    for q in range(10):
        lam, shp = [], []
        for f0, z0, s in ((120.0, 0.01, fixed[:, 0]), (300.0, 0.02, fixed[:, 1]),
                          (450.0, 0.015, None), (450.0, 0.015, None)):
            f = f0 * (1 + 0.002 * rng.normal())
            z = z0 * (1 + 0.05 * rng.normal())
            lam.append(-z * 2 * np.pi * f + 2j * np.pi * f * np.sqrt(1 - z * z))
            shp.append((s if s is not None else plane @ rng.normal(size=2))
                       + 0.05 * rng.normal(size=6))
        for _ in range(int(rng.integers(0, 6))):      # noise, out of band, overdamped
            f, z = rng.uniform(50, 900), rng.choice([rng.uniform(0.001, 0.1), 0.5])
            lam.append(-z * 2 * np.pi * f + 2j * np.pi * f * np.sqrt(1 - z * z))
            shp.append(rng.normal(size=6) + 1j * rng.normal(size=6))
        poles.append(np.array(lam))
        shapes.append(np.array(shp).T)
    shapes = shapes if with_shapes else None
    d = stabilise(list(range(4, 24, 2)), poles, shapes, band_hz=(100.0, 800.0))
    want = _stable_direct(poles, shapes, band_hz=(100.0, 800.0))
    assert all(np.array_equal(a, b) for a, b in zip(d.stable, want))
    assert 20 < sum(int(s.sum()) for s in want) < sum(len(p) for p in poles)
