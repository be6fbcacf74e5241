"""Stream conditioning (diagnostics.stream) and the monitor's side of it, no ROS: which
blocks continue a stream, what a duplicate, an odd rate, a restart and a lasting rate
change are; JointState samples dropped one at a time; a monitor keeping its baseline and
level across a rate change and across samples whose spectra overflow."""
import numpy as np
import pytest

from diagnostics import synthetic
from diagnostics.detector import ERROR
from diagnostics.monitor import ModalMonitor, MonitorConfig
from diagnostics.stream import (RATE_CONFIRM_BLOCKS, RATE_CONFIRM_S, AnalysisQueue,
                                GapTracker, SampleBatcher, StreamConditioner, block_rate_hz,
                                fill_channel_gaps, gap_free_pieces)

FS = 2000.0
T0 = 1.7e9          # epoch stamps: the resolution the rate estimate must live with


def _block(t0, n, fs=FS, channels=3):
    t = t0 + np.arange(n) / fs
    return t, np.ones((n, channels))


def _stream(blocks, n=100, fs=FS, t0=T0):
    """A conditioner fed ``blocks`` contiguous blocks; (conditioner, next start time)."""
    c = StreamConditioner()
    for k in range(blocks):
        assert c.check(*_block(t0 + k * n / fs, n, fs)).accepted
    return c, t0 + blocks * n / fs


def test_rate_and_pieces_of_a_block():
    t, _ = _block(T0, 200)
    assert block_rate_hz(t) == pytest.approx(FS, rel=1e-6)
    t = np.delete(t, [50, 51, 52])            # three samples missing: two pieces
    assert gap_free_pieces(t) == [(0, 50), (50, 197)]
    assert block_rate_hz(t) == pytest.approx(FS, rel=1e-6)
    # 4 steps of epoch stamps (~2e-7 s resolution): 1e-4 of the rate
    assert block_rate_hz(t[:5]) is None and block_rate_hz(t[:5], 1) == pytest.approx(FS, rel=1e-3)


def test_first_block_sets_the_rate_and_continuing_blocks_pass():
    c, t_next = _stream(5)
    assert c.sample_rate_hz == pytest.approx(FS, rel=1e-6)
    v = c.check(*_block(t_next + 1.0, 100))       # a gap: accepted (the monitor counts it)
    assert v.accepted and not v.restart and not v.rate_change
    assert v.sample_rate_hz == c.sample_rate_hz


def test_half_spacing_block_is_refused_and_the_stream_goes_on():
    c, t_next = _stream(20)
    v = c.check(*_block(t_next, 100, fs=2 * FS))
    assert v.reason == 'rate_mismatch' and '4000 Hz' in v.detail and '2000 Hz' in v.detail
    assert c.sample_rate_hz == pytest.approx(FS, rel=1e-6) and c.last_t < t_next
    v = c.check(*_block(t_next, 100))          # the stream's next block, as if nothing
    assert v.accepted and not v.rate_change and c.rate_changes == 0


def test_duplicated_and_overlapping_blocks_are_refused_not_restarts():
    c = StreamConditioner()
    n = 3000                                     # 1.5 s blocks: further back than a restart
    for k in range(4):
        t, x = _block(T0 + k * n / FS, n)
        assert c.check(t, x).accepted
        v = c.check(t, x)                        # the same block again
        assert v.reason == 'duplicate_block' and 'same block' in v.detail
    v = c.check(*_block(t[0] + 0.3, n))          # overlapping the last one
    assert v.reason == 'duplicate_block' and 'overlaps' in v.detail
    assert c.restarts == 0
    assert c.check(*_block(t[-1] + 1 / FS, n)).accepted


def test_time_back_a_little_is_bad_far_is_a_restart():
    c, t_next = _stream(100)                     # recent blocks: the last 0.4 s of 5 s
    assert c.check(*_block(t_next - 0.2, 100)).reason == 'duplicate_block'
    assert c.check(*_block(t_next - 0.7, 100)).reason == 'non_monotonic_time'
    v = c.check(*_block(T0, 100))                # back to the stream's start: a restart
    assert v.accepted and v.restart and c.restarts == 1
    assert c.check(*_block(T0 + 100 / FS, 100)).accepted       # the new stream goes on


def test_a_lasting_rate_change_is_accepted_after_it_lasted():
    c, t_next = _stream(20)
    n, fs2 = 400, 2 * FS
    t, refused = t_next, 0
    while True:
        v = c.check(*_block(t, n, fs2))
        t += n / fs2
        if v.accepted:
            break
        assert v.reason == 'rate_mismatch'
        refused += 1
        assert refused < 100
    assert v.rate_change and v.sample_rate_hz == pytest.approx(fs2, rel=1e-6)
    # refused until both hold: RATE_CONFIRM_BLOCKS blocks and RATE_CONFIRM_S of stream
    assert refused + 1 >= RATE_CONFIRM_BLOCKS and (refused + 1) * n / fs2 >= RATE_CONFIRM_S - 1e-9
    assert refused * n / fs2 < RATE_CONFIRM_S
    assert c.rate_changes == 1 and c.check(*_block(t, n, fs2)).accepted


def test_an_odd_block_between_new_rate_blocks_starts_the_count_again():
    c, t_next = _stream(20)
    fs2, n = 4000.0, 4000                         # 1 s blocks at the new rate
    assert c.check(*_block(t_next, n, fs2)).reason == 'rate_mismatch'
    assert c.check(*_block(t_next + 1.0, 100)).accepted           # the old rate again
    for k in range(RATE_CONFIRM_BLOCKS - 1):
        assert c.check(*_block(t_next + 2.0 + k, n, fs2)).reason == 'rate_mismatch'
    assert c.check(*_block(t_next + 2.0 + RATE_CONFIRM_BLOCKS - 1, n, fs2)).rate_change


@pytest.mark.parametrize('bad, reason', [
    (lambda t, x: (t[:0], x[:0]), 'empty_block'),
    (lambda t, x: (np.where(np.arange(len(t)) == 3, np.nan, t), x), 'non_finite'),
    (lambda t, x: (t, np.full_like(x, np.inf)), 'non_finite'),
    (lambda t, x: (np.r_[t[:5], t[4:-1]], x), 'non_monotonic_time'),
])
def test_malformed_blocks_change_nothing(bad, reason):
    c, t_next = _stream(5)
    state = (c.last_t, c.sample_rate_hz)
    assert c.check(*bad(*_block(t_next, 100))).reason == reason
    assert (c.last_t, c.sample_rate_hz) == state


def test_a_block_with_a_nan_in_one_channel_continues_the_stream():
    c, t_next = _stream(5)
    t, x = _block(t_next, 100)
    x[3, 1] = np.nan
    assert c.check(t, x).accepted and c.last_t == t[-1]


def test_a_nan_is_a_gap_of_its_channel_only():
    """The other channels keep their samples untouched; the missing ones are bridged on
    their own channel (a line between its neighbours, the previous block's last sample
    before the first) and counted per channel."""
    x = np.column_stack([np.arange(8.0), 10.0 + np.arange(8.0), np.full(8, np.nan)])
    x[[2, 3], 0] = np.nan
    x[0, 1] = np.inf
    x[7, 1] = np.nan
    out, lost = fill_channel_gaps(x, last_row=np.array([-1.0, 9.0, 5.0]))
    assert lost.tolist() == [2, 2, 8]
    assert out[:, 0].tolist() == list(np.arange(8.0))           # bridged on its line
    assert out[0, 1] == 10.0 and out[7, 1] == 16.0 and out[1:7, 1].tolist() == \
        (10.0 + np.arange(1.0, 7.0)).tolist()                   # flat beyond the last
    assert np.all(out[:, 2] == 5.0)                             # none finite: the last value
    same, none = fill_channel_gaps(out)
    assert not none.any() and np.array_equal(same, out)
    assert fill_channel_gaps(np.full((3, 1), np.nan))[0].tolist() == [[0.0]] * 3


def test_monitor_keeps_the_other_channels_whole_across_one_channels_nans():
    """NaN samples in one channel: the monitor analyses the same windows as without them
    (no segment lost on the others) and counts the channel's samples as missing."""
    _, y, _ = synthetic.simulate([12.0, 31.0, 47.0], 40.0, 200.0, n_out=3, seed=2)
    bad = y.copy()
    bad[::97, 2] = np.nan
    runs = []
    for data in (y, bad):
        # a window per hop (no steady hops left out): their times tell a lost segment
        mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=200.0, steady_hops=1))
        res = []
        for a in range(0, len(data), 100):
            res += mon.add(data[a:a + 100], a / 200.0)
        runs.append((mon, res))
    (m0, r0), (m1, r1) = runs
    assert r0 and [r.t_end_s for r in r1] == [r.t_end_s for r in r0]
    assert m1.health.faulty() == [2] and m1.health.faults[2].kind == 'missing'
    assert all(np.isfinite(r.report.stiffness_ratio_estimate()) or not r.report.baseline_ready
               for r in r1)


def test_joint_state_samples_are_dropped_alone():
    b = SampleBatcher(50)
    t = T0 + np.arange(120) / 500.0
    out, bad = [], []
    for k, tk in enumerate(t):
        row = {10: [np.nan, 1.0], 40: [np.nan, np.inf]}.get(k, [float(k), 1.0])
        for stamp in ([tk, tk] if k == 20 else [tk - 0.5 if k == 30 else tk]):
            reason, _, block = b.add(stamp, row)
            bad += [reason] if reason else []
            out += [block] if block is not None else []
    # a NaN in one value: counted, kept (a gap of that channel); the duplicate stamp, the
    # backward stamp and the sample with no finite value: dropped, one count each
    assert bad == ['non_finite', 'non_monotonic_time', 'non_monotonic_time', 'non_finite']
    kept = np.concatenate([blk[0] for blk in out])
    rows = np.concatenate([blk[1] for blk in out])
    assert len(out) == 2 and all(len(blk[0]) == 50 for blk in out)
    assert np.all(np.diff(kept) > 0) and t[30] not in kept and t[40] not in kept
    assert t[20] in kept and t[31] in kept            # the rest of the batch is kept
    at10 = rows[np.flatnonzero(kept == t[10])[0]]
    assert np.isnan(at10[0]) and at10[1] == 1.0       # the other channel keeps its value
    assert np.count_nonzero(~np.isfinite(rows)) == 1


def test_joint_state_restart_ends_the_batch():
    b = SampleBatcher(50)
    for k in range(20):
        assert b.add(T0 + k / 500.0, [1.0]) == (None, '', None)
    reason, _, block = b.add(T0 - 100.0, [1.0])        # the source restarted
    assert reason is None and len(block[0]) == 20 and block[0][-1] == T0 + 19 / 500.0


def _monitor_at_error(fs=FS):
    """A monitor with a learnt baseline of modes 60/110/230 Hz, then all of them 8 % lower
    until ERROR; (monitor, next stream time s, shapes)."""
    u, y, shapes = synthetic.simulate([60, 110, 230], 20.0, fs, n_out=3, noise_rel=0.05,
                                      seed=1)
    u2, y2, _ = synthetic.simulate([55.2, 101.2, 211.6], 20.0, fs, n_out=3, noise_rel=0.05,
                                   seed=2, shapes=shapes)
    data = np.vstack([np.column_stack([u, y]), np.column_stack([u2, y2])])
    m = ModalMonitor(3, 1, MonitorConfig(sample_rate_hz=fs, window_s=5.0, baseline_windows=3))
    for k in range(0, len(data), 1000):
        m.add(data[k:k + 1000], k / fs)
    assert m.tracker.baseline_ready and m.detector.level == ERROR
    return m, len(data) / fs, shapes


def test_overflowing_samples_are_skipped_as_a_gap_keeping_baseline_and_level():
    m, t, shapes = _monitor_at_error()
    base = [tr.baseline_hz for tr in m.tracker.tracks]
    u, y, _ = synthetic.simulate([55.2, 101.2, 211.6], 10.0, FS, n_out=3, noise_rel=0.05,
                                 seed=3, shapes=shapes)
    data = np.column_stack([u, y])
    data[1000:1100] = 1e300                      # finite, but its spectra overflow
    done = m.windows_analysed
    for k in range(0, len(data), 100):
        m.add(data[k:k + 100], t + k / FS)
    assert m.overflow_pieces >= 1 and 'overflow' in m.last_overflow
    assert m.windows_analysed > done + 5         # the windows went on
    assert [tr.baseline_hz for tr in m.tracker.tracks] == base
    assert m.detector.level == ERROR


def test_resampled_monitor_keeps_baseline_and_level_and_tracks_at_the_new_rate():
    m, t, shapes = _monitor_at_error()
    base = [tr.baseline_hz for tr in m.tracker.tracks]
    fs2 = 2 * FS
    m2 = m.resampled(MonitorConfig(sample_rate_hz=fs2, window_s=5.0, baseline_windows=3))
    assert m2.cfg.sample_rate_hz == fs2 and m2.cfg.nperseg == 2 * m.cfg.nperseg  # re-derived
    assert m2.cfg.band_hz[1] == pytest.approx(0.4 * fs2)
    # the sequential test's baseline, charts and held alarm go with it
    assert m.sequential is not None and m2.sequential is m.sequential
    u, y, _ = synthetic.simulate([55.2, 101.2, 211.6], 15.0, fs2, n_out=3, noise_rel=0.05,
                                 seed=4, shapes=shapes)
    data = np.column_stack([u, y])
    results = []
    for k in range(0, len(data), 2000):
        results += m2.add(data[k:k + 2000], t + k / fs2)
    assert len(results) >= 5
    assert [tr.baseline_hz for tr in m2.tracker.tracks] == base
    assert all(r.level == ERROR for r in results)
    # at the new rate: the cracked modes (within 4 %: 5 s windows of a 3 % damped mode
    # scatter by 2 %; the healthy ones are 8.7 % away), every one shifted beyond the
    # ERROR threshold against the old baseline
    seen = [tr for tr in results[-1].report.modes if np.isfinite(tr.freq_hz)]
    assert len(seen) == 3, seen
    for tr, f_true in zip(sorted(seen, key=lambda tr: tr.freq_hz), [55.2, 101.2, 211.6]):
        assert abs(tr.freq_hz - f_true) < 0.04 * f_true and tr.shift_percent < -5.0, tr


def test_verdict_counts_the_non_finite_samples_kept_per_channel():
    c, t0 = _stream(2)
    assert c.check(*_block(t0, 100)).non_finite is None
    t, x = _block(t0 + 0.05, 100)
    x[[3, 7], 1] = np.nan
    x[5, 2] = np.inf
    v = c.check(t, x)
    assert v.accepted and v.non_finite.tolist() == [0, 2, 1]
    t, x = _block(t0 + 0.1, 100)
    x[:] = 1e308                        # finite samples whose sum overflows: none missing
    assert c.check(t, x).non_finite is None


def test_analysis_queue_counts_bytes_and_stream_seconds_in_and_out():
    t, x = _block(T0, 100)              # 0.05 s, 800 + 2400 bytes
    q = AnalysisQueue(limit_bytes=2 * (t.nbytes + x.nbytes))
    taken = []
    assert q.admit(t, x, lambda: taken.append(1) or True)
    assert q.admit(t, x, lambda: True)
    assert q.queued_bytes == 2 * (t.nbytes + x.nbytes)
    assert q.backlog_s() == pytest.approx(0.1, abs=1e-6)
    # over the byte limit: refused before the queue is asked
    assert not q.admit(t, x, lambda: taken.append(2) or True) and taken == [1]
    q.taken(t, x)
    assert not q.admit(t, x, lambda: False)         # the queue itself full: not counted
    assert q.queued_bytes == t.nbytes + x.nbytes
    assert q.backlog_s() == pytest.approx(0.05, abs=1e-6)
    q.taken(t, x)
    assert q.queued_bytes == 0 and q.backlog_s() == 0.0


def test_gap_tracker_splits_at_gaps_and_restarts_and_counts_the_lost_time():
    g = GapTracker()
    t = T0 + np.arange(100) / FS
    [p] = g.split(t, FS)
    assert (p.start, p.stop, p.event) == (0, 100, '')     # nothing before: no gap
    g.seen(t)
    nxt = t[-1] + np.arange(1, 101) / FS
    assert g.split(nxt, FS)[0].event == ''                 # continues
    g.seen(nxt)
    # 10 samples missing before the block, and 5 inside it (a JointState batch)
    late = nxt[-1] + np.r_[np.arange(11, 51), np.arange(56, 116)] / FS
    pieces = g.split(late, FS)
    assert [(p.start, p.stop, p.event) for p in pieces] == [(0, 40, 'gap'), (40, 100, 'gap')]
    assert pieces[0].gap_s == pytest.approx(11 / FS, abs=1e-6)
    assert g.gaps == 2 and g.lost_s == pytest.approx(15 / FS, abs=2e-6)
    g.seen(late)
    back = T0 + np.arange(100) / FS                        # time went back: a restart
    assert g.split(back, FS)[0].event == 'restart'
    assert [p.event for p in g.split(back + 100.0, FS, fresh=True)] == ['']   # new monitor
    assert g.gaps == 2
