"""Coverage from the data (diagnostics/survey.py): the survey finds the modes a stream
holds over the whole band, a mode the monitor's band leaves out is named (never a silent
OK), and the window is chosen to track it unless the user fixed window or band. Systems
built here with scipy: a 3-storey shear frame at 200 Hz (first mode 1.97 Hz, below the
default band 2.34-80 Hz), a chain whose fundamental is 0.9 Hz at 100 Hz, a chain whose
modes are all in the band, and noise alone."""
import json
import subprocess

import numpy as np
import pytest
from chain_support import chain, shear_frame, simulate_chain, simulate_frame
from conftest import executable
from scipy import signal

from cm_base.status import Status
from diagnostics.detector import OK, WARN
from diagnostics.monitor import ModalMonitor, MonitorConfig, derive_settings, nyquist_reasons
from diagnostics.node import DiagnosticsNode
from diagnostics.survey import SpectralSurvey, window_needed_s

STOREY_K_N_M = 773.0       # unit floor masses: modes 1.97, 5.52, 7.97 Hz


def run(mon, y, fs, block_s=1.0):
    res = []
    step = int(block_s * fs)
    for i in range(0, len(y), step):
        res += mon.add(y[i:i + step])
    return res


def near(peaks, f_hz, tol):
    return [p for p in peaks if abs(p.freq_hz - f_hz) <= tol]


def test_survey_finds_the_modes_of_each_system_and_none_in_noise():
    _, f_frame = shear_frame([STOREY_K_N_M] * 3)
    assert f_frame[0] == pytest.approx(1.97, abs=0.01)
    fs = 200.0
    sv = SpectralSurvey(3, fs)
    sv.add(simulate_frame(fs, [(40.0, [STOREY_K_N_M] * 3)], seed=1))
    assert sv.ready
    line = fs / sv.nperseg
    for f in f_frame:
        assert len(near(sv.peaks(), f, 2.5 * line)) == 1, (f, sv.peaks())
    assert not any(p.close_pair for p in sv.peaks())
    # the chain: fundamental 0.9 Hz at 100 Hz
    M, K, C, f_chain = chain(3, k_top_n_m=160.0)
    assert f_chain[0] == pytest.approx(0.9, abs=0.01)
    sv = SpectralSurvey(3, 100.0)
    sv.add(simulate_chain(M, K, C, 100.0, 40.0, seed=2)[1])
    assert near(sv.peaks(), f_chain[0], 2.5 * 100.0 / sv.nperseg), sv.peaks()
    # noise alone (white and low-passed), several realisations: no peak invented
    rng = np.random.default_rng(5)
    b, a = signal.butter(2, 0.1)
    for _ in range(4):
        for x in (rng.normal(size=(8000, 3)),
                  signal.lfilter(b, a, rng.normal(size=(8000, 3)), axis=0)):
            sv = SpectralSurvey(3, 200.0)
            sv.add(x)
            assert sv.ready and sv.peaks() == [], sv.peaks()



def test_survey_thins_its_segments_once_long_given_and_keeps_its_peaks():
    """From THIN_AFTER_SEGMENTS on one segment of THIN_EVERY is transformed (the rest of
    the stream passed over, in blocks of any size): the count follows that schedule, and
    the peaks picked at the end are the frame's three modes, as at the verdict."""
    from diagnostics.survey import SURVEY_SEGMENTS, THIN_AFTER_SEGMENTS, THIN_EVERY
    fs = 200.0
    y = simulate_frame(fs, [(400.0, [STOREY_K_N_M] * 3)], seed=3)
    sv = SpectralSurvey(3, fs)
    n = sv.nperseg
    for i in range(0, len(y), 37):          # odd blocks: the skips straddle them
        sv.add(y[i:i + 37])
    # segment starts: half a segment apart up to the verdict's last, one apart after it,
    # THIN_EVERY apart from the one after the THIN_AFTER_SEGMENTS-th
    starts = [0]
    while starts[-1] + n <= len(y):
        k = len(starts)
        starts.append(starts[-1] + (n // 2 if k <= SURVEY_SEGMENTS else
                                    n * (THIN_EVERY if k > THIN_AFTER_SEGMENTS else 1)))
    assert sv.n_segments == len(starts) - 1 > THIN_AFTER_SEGMENTS + 2
    whole = SpectralSurvey(3, fs)
    whole.add(y)
    assert whole.n_segments == sv.n_segments
    np.testing.assert_allclose(whole.G, sv.G, rtol=1e-5, atol=1e-6 * np.abs(sv.G).max())
    _, f_frame = shear_frame([STOREY_K_N_M] * 3)
    for f in f_frame:
        assert len(near(sv.peaks(), f, 2.5 * fs / n)) == 1, (f, sv.peaks())

def test_two_shapes_at_one_frequency_is_a_close_pair():
    """Two independent responses at 3.0 and 3.05 Hz (half a line apart), each seen by
    other channels: the second singular value peaks there too."""
    fs, n = 200.0, 8000
    rng = np.random.default_rng(3)
    modes = []
    for f in (3.0, 3.05):
        b, a = signal.iirpeak(f, 60.0, fs)
        modes.append(signal.lfilter(b, a, rng.normal(size=n)))
    y = np.column_stack([modes[0], modes[1], modes[0] - modes[1]]) \
        + 0.01 * rng.normal(size=(n, 3))
    sv = SpectralSurvey(3, fs)
    sv.add(y)
    pair = near(sv.peaks(), 3.0, 0.3)
    assert len(pair) == 1 and pair[0].close_pair, sv.peaks()


def test_survey_sums_the_hermitian_cross_spectra_of_its_segments():
    # the sums built from the upper triangle (mirrored below) against each segment's full
    # outer products, formed here directly from numpy's FFT
    fs, n_ch = 200.0, 3
    sv = SpectralSurvey(n_ch, fs)
    x = np.random.default_rng(3).standard_normal((int(2.5 * sv.nperseg), n_ch))
    x[:, 1] += 0.5 * x[:, 0]
    sv.add(x)
    want = np.zeros(sv.G.shape, complex)
    for k in range(sv.n_segments):
        seg = x[k * sv.step:k * sv.step + sv.nperseg]
        X = np.fft.rfft((seg - seg.mean(axis=0)) * sv.window[:, None], axis=0)[:sv.n_bins]
        want += np.add.reduceat(np.einsum('fi,fj->fij', X, X.conj()), sv._starts, axis=0)
    assert sv.n_segments == 4
    assert np.allclose(sv.G, want, rtol=1e-4, atol=1e-4 * np.abs(want).max())
    assert np.allclose(sv.G, np.conj(np.transpose(sv.G, (0, 2, 1))))


def test_default_window_names_the_untracked_first_mode_with_the_window_needed():
    fs = 200.0
    y = simulate_frame(fs, [(60.0, [STOREY_K_N_M] * 3)], seed=4)
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs))    # window 10 s, fixed
    assert mon.cfg.band_hz[0] == pytest.approx(2.34, abs=0.01)
    res = run(mon, y, fs)
    late = [r for r in res if r.t_end_s > 25.0]      # the survey's verdict at ~20 s
    assert late and all(r.coverage for r in late)
    for r in late:
        (g,) = r.coverage
        assert g.peak.freq_hz == pytest.approx(1.97, abs=0.15) and not g.excluded
        assert r.level >= WARN
        assert 'not tracked: window 10 s is too short' in g.message
        assert f'>= {g.window_needed_s:g} s needed' in g.message
    w = late[-1].coverage[0].window_needed_s
    # the window needed tracks it by derive_settings' own rule, a shorter one does not
    assert derive_settings(fs, w, 3)[0]['band_hz'][0] <= 1.97 / 1.2
    assert 40.0 / 1.97 <= w <= 120.0
    assert window_needed_s(1.97, fs, 3) == w


def test_explicit_band_is_named_at_ok():
    fs = 200.0
    y = simulate_frame(fs, [(60.0, [STOREY_K_N_M] * 3)], seed=4)
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, band_hz=(3.0, 80.0),
                                               window_auto=True))
    res = run(mon, y, fs)
    late = [r for r in res if r.t_end_s > 25.0]
    assert late and mon.cfg.window_s == 10.0 and mon.window_choice == ''
    for r in late:
        (g,) = r.coverage
        assert g.excluded and 'outside the given band 3-80 Hz' in g.message
        assert r.level == r.tracking_level      # coverage does not lift the level
    assert sum(r.level == OK for r in late) >= 0.8 * len(late)
    # the status says it at OK, in the message and the key/values
    st = Status()
    DiagnosticsNode._coverage(st, late[-1], mon)
    assert st.level == OK and 'outside the given band' in st.message
    assert st.values['coverage_untracked'] == 1
    assert st.values['coverage_1_hz'] == pytest.approx(1.97, abs=0.15)


def test_modes_all_in_the_band_change_nothing():
    M, K, C, f = chain(3, k_top_n_m=4e4)           # 14, 40, 57 Hz at 200 Hz
    fs = 200.0
    y = simulate_chain(M, K, C, fs, 50.0, seed=6)[1]
    auto = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, window_auto=True))
    fixed = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, survey=False))
    ra, rf = run(auto, y, fs), run(fixed, y, fs)
    assert auto.window_choice == '' and auto.cfg.window_s == 10.0
    assert auto.survey.ready and not any(r.coverage for r in ra)
    # the same verdicts (the auto monitor learns after the survey's verdict, so its
    # windows fall elsewhere): the survey lifts nothing
    assert all(r.level == r.tracking_level for r in ra)
    assert max(r.level for r in ra) == max(r.level for r in rf) == OK
    st = Status()
    DiagnosticsNode._coverage(st, ra[-1], auto)
    assert st.values['coverage_untracked'] == 0 and 'coverage' not in st.message


def test_auto_window_tracks_the_first_mode_and_flags_a_storey_stiffness_loss():
    """Storey 2 loses 10 % at 120 s (first mode -1.9 %): flagged within 300 s of stream."""
    fs, k = 200.0, STOREY_K_N_M
    _, f0 = shear_frame([k, k, k])
    _, f1 = shear_frame([k, 0.9 * k, k])
    assert (f1[0] / f0[0] - 1) * 100 == pytest.approx(-1.9, abs=0.1)
    y = simulate_frame(fs, [(120.0, [k, k, k]), (180.0, [k, 0.9 * k, k])], seed=7)
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, window_auto=True))
    res = run(mon, y, fs)
    assert mon.cfg.window_s >= 40.0 / 2.0 and 'window 10 s ->' in mon.window_choice
    assert mon.cfg.band_hz[0] <= f0[0] / 1.2
    ready = [r for r in res if r.report.baseline_ready]
    assert ready and not any(r.coverage for r in ready)
    healthy = [r for r in ready if r.t_end_s < 120.0]
    # now inside the band, the first mode is identified in a fair share of the windows
    # (37-65 % over three realisations: SSI at the band's low edge; 0 % before)
    seen = [any(abs(m.freq_hz - f0[0]) < 0.05 * f0[0] for m in r.modes) for r in healthy]
    assert np.mean(seen) >= 0.25, seen
    assert healthy and all(r.level == OK for r in healthy), \
        [(r.t_end_s, r.level, r.blind) for r in healthy]
    flagged = [r for r in ready if r.t_end_s > 120.0 and r.level >= WARN and r.blind is None]
    assert flagged and flagged[0].t_end_s <= 300.0


def test_auto_window_tracks_a_0_9_hz_fundamental_at_100_hz():
    M, K, C, f = chain(3, k_top_n_m=160.0)
    fs = 100.0
    y = simulate_chain(M, K, C, fs, 150.0, seed=8)[1]
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, window_auto=True))
    res = run(mon, y, fs)
    assert mon.cfg.window_s >= 40.0 / f[0] - 1.0, mon.window_choice
    ready = [r for r in res if r.report.baseline_ready]
    assert ready and not any(r.coverage for r in ready)
    base = [t.baseline_hz for t in ready[-1].report.modes if not t.is_new]
    assert any(abs(b - f[0]) < 0.03 * f[0] for b in base), base


def test_the_window_choice_is_capped_and_says_so():
    M, K, C, f = chain(3, k_top_n_m=160.0)
    fs = 100.0
    y = simulate_chain(M, K, C, fs, 40.0, seed=9)[1]
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=fs, window_auto=True,
                                               window_max_s=20.0))
    run(mon, y, fs)
    assert mon.cfg.window_s == 20.0 and 'capped at window_max_s 20 s' in mon.window_choice


def test_nyquist_reasons_give_the_blind_and_the_conflict_reason():
    blind, conflict = nyquist_reasons(2000.0, (1200.0, 3000.0), [1500.0])
    assert blind.startswith('band 1200-3000 Hz lies above the Nyquist frequency 1000 Hz')
    assert 'band_hz 1200-3000 Hz reaches above Nyquist 1000 Hz' in conflict
    assert 'baseline_hz 1500 Hz at or above Nyquist 1000 Hz' in conflict
    assert nyquist_reasons(2000.0, (10.0, 800.0), [100.0]) == ('', '')
    assert nyquist_reasons(2000.0, (10.0, 1500.0))[0] == ''


def test_analyze_json_names_the_untracked_mode(tmp_path):
    fs = 200.0
    y = simulate_frame(fs, [(40.0, [STOREY_K_N_M] * 3)], seed=10)
    t = np.arange(len(y)) / fs
    path = tmp_path / 'frame.csv'
    np.savetxt(path, np.column_stack([t, y]), delimiter=',', header='time,f1,f2,f3',
               comments='', fmt='%.9g')
    res = subprocess.run([executable('cm_sim'), 'analyze', str(path), '--input-channel', '',
                          '--window-s', '10', '--json'],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    rows = [json.loads(line) for line in res.stdout.splitlines()]
    late = [r for r in rows if r['t_end_s'] > 25.0]
    assert late and all(r['level'] != 'OK' for r in late)
    cov = late[-1]['coverage']
    assert len(cov) == 1 and cov[0]['freq_hz'] == pytest.approx(1.97, abs=0.15)
    assert cov[0]['window_needed_s'] >= 20.0 and not cov[0]['excluded']
    assert 'window 10 s is too short' in cov[0]['message']


# streams at a multiple of real time: on the real-time worker (test/conftest.py)
@pytest.mark.xdist_group('real_time')
@pytest.mark.parametrize('window_s', [9.0, 10.0])
def test_node_names_the_untracked_mode_or_chooses_the_window(node_process, ros_node,
                                                             window_s):
    """The frame's blocks through a real diagnostics node over DDS. window_s 9 (given):
    WARN naming the 1.97 Hz mode and the window it needs, in the message and the
    key/values. window_s at its default 10: the window is chosen and said, the mode
    tracked (no coverage words)."""
    import time

    from conftest import wait_for
    from hardening_support import StatusWatcher
    from std_msgs.msg import Float64MultiArray

    from cm_base.messages import table_to_msg
    fs = 200.0
    y = simulate_frame(fs, [(75.0, [STOREY_K_N_M] * 3)], seed=11)
    t = 1.7e9 + np.arange(len(y)) / fs
    diag = node_process('diagnostics', params={'input_channel': '', 'window_s': window_s,
                                               'publish_period_s': 0.25},
                        ros_args=['-r', 'gearbox/vibration:=/frame/vibration'])
    watcher = StatusWatcher(ros_node)
    pub = ros_node.create_publisher(Float64MultiArray, '/frame/vibration', 100)
    assert wait_for(lambda: pub.get_subscription_count() > 0, 20)
    n = int(fs)
    try:
        for k in range(0, len(y), n):       # 1 s blocks at 4x real time
            pub.publish(table_to_msg(np.column_stack([t[k:k + n], y[k:k + n]]),
                                     ['time', 'f1', 'f2', 'f3']))
            time.sleep(0.25)
        time.sleep(1.0)
        seen = watcher.since(0.0)
        if window_s == 9.0:
            st = [s for s in seen if 'coverage' in s[1]]
            assert st, (watcher.last(), diag.output()[-3000:])
            level, message, kv = st[-1][:3]
            assert level == 'WARN' and 'not tracked: window 9 s is too short' in message
            assert int(kv['coverage_untracked']) == 1
            assert abs(float(kv['coverage_1_hz']) - 1.97) < 0.15
            assert float(kv['coverage_1_window_needed_s']) >= 20.0
        else:
            st = [s for s in seen if 'coverage_window_choice' in s[2]
                  and 'modes at baseline' in s[1]]
            assert st, ([s[:2] for s in seen[-5:]], diag.output()[-3000:])
            level, message, kv = st[-1][:3]
            assert not any('coverage' in s[1] for s in seen)
            assert 'window 10 s ->' in kv['coverage_window_choice']
            assert level == 'OK' and 'coverage' not in message
            assert float(kv['config_window_s']) >= 20.0 and int(kv['coverage_untracked']) == 0
    finally:
        print('--- diagnostics log ---\n' + diag.output()[-4000:])
    assert diag.alive()
