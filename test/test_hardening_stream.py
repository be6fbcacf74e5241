"""Stream integrity over real DDS: no odd block can hide a raised alarm.

A diagnostics process watches a 2 kHz stream of a known modal system (modes at 60, 110
and 230 Hz), published from this test in 100-row blocks. All modes drop 8 % and the
status turns ERROR; then, one after the other, a block with half the stream's sample
spacing, duplicated 1.5 s blocks, a block of finite 1e300 values and a lasting change of
the stream to 4 kHz. Each odd block is counted (rate_mismatch, duplicate_block,
numeric_overflow), the level never leaves ERROR, the baseline's modes never change and
nothing is taken as a restart; the rate change re-derives the settings (4 kHz in the
configuration) and keeps both. JointState: each bad sample (NaN, duplicate or backward
stamp) is dropped and counted alone, the rest of its batch analysed. Huge blocks are
refused before they are copied, and the node's resident memory stays flat over them.
"""
import time

import numpy as np
from conftest import wait_for
from hardening_support import StatusWatcher, mode_values, rss_mb

from cm_base.messages import seconds_to_time, table_to_msg
from diagnostics.synthetic import simulate

FS = 2000.0
MODES_HZ = np.array([60.0, 110.0, 230.0])
DROP = 0.92                     # every mode 8 % lower: beyond error_shift_percent (5 %)
NAMES = ['time', 'input_torque', 'a', 'b', 'c']
EPOCH = 1.7e9
RTF = 8.0                       # published 8x faster than real time
DIAG = {'window_s': 5.0, 'baseline_windows': 3, 'publish_period_s': 0.25,
        'stale_timeout_s': 20.0, 'hardware_id': 'stream_box'}


class Stream:
    """A continuous stream of the modal system (healthy, or cracked) published as blocks
    of labelled samples at RTF x real time; ``t`` is the next sample's time (s)."""

    def __init__(self, node, topic):
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray
        self.pub = node.create_publisher(Float64MultiArray, topic,
                                         QoSProfile(depth=1000,
                                                    reliability=ReliabilityPolicy.RELIABLE))
        self.t = EPOCH
        u, y, self.shapes = simulate(MODES_HZ, 25.0, FS, n_out=3, noise_rel=0.05, seed=1)
        self._rows = np.column_stack([u, y])
        self._seed = 2

    def crack(self, fs=FS, duration_s=60.0):
        """From now on the cracked system sampled at ``fs`` (Hz)."""
        u, y, _ = simulate(MODES_HZ * DROP, duration_s, fs, n_out=3, noise_rel=0.05,
                           seed=self._seed, shapes=self.shapes)
        self._seed += 1
        self._rows, self.fs = np.column_stack([u, y]), fs

    fs = FS

    def take(self, n):
        """The next ``n`` samples as a table (time first); the stream moves on."""
        rows, self._rows = self._rows[:n], self._rows[n:]
        assert len(rows) == n, 'simulated stream too short for the test'
        table = np.column_stack([self.t + np.arange(n) / self.fs, rows])
        self.t += n / self.fs
        return table

    def send(self, table):
        self.pub.publish(table_to_msg(table, NAMES))

    def play(self, duration_s, rows=100, until=None):
        """Publish ``duration_s`` of stream, paced; stop early once ``until()`` holds."""
        wall0, n = time.monotonic(), int(round(duration_s * self.fs / rows))
        for k in range(n):
            self.send(self.take(rows))
            if until is not None and k % 20 == 0 and until():
                return True
            delay = wall0 + (k + 1) * rows / self.fs / RTF - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        return until() if until is not None else None


def _count(st, reason):
    return int(st[2][f'bad_input_{reason}'])


def test_odd_blocks_leave_a_raised_error_raised_and_are_counted(node_process, ros_node):
    diag = node_process('diagnostics', params=DIAG,
                        ros_args=['-r', '__ns:=/st', '-r', 'gearbox/vibration:=/st/vib'])
    watcher = StatusWatcher(ros_node, 'st/diagnostics: modal tracking')
    s = Stream(ros_node, '/st/vib')
    assert wait_for(lambda: s.pub.get_subscription_count() > 0, 30), diag.output()
    try:
        assert s.play(25.0, until=lambda: 'modes at baseline' in (watcher.last() or ('',) * 2)[1])
        s.crack()
        assert s.play(30.0, until=lambda: watcher.last()[0] == 'ERROR'), (watcher.last(),
                                                                         diag.output()[-3000:])
        s.play(1.0)
        st = watcher.wait(lambda h: h[0] == 'ERROR', 10)
        base = mode_values(st[2], 'baseline_hz')
        assert len(base) == 3 and all(np.min(np.abs(MODES_HZ - f)) / f < 0.02
                                      for f in base.values()), base

        def still_error(since, reason, at_least):
            """ERROR all along since ``since`` (wall), ``reason`` counted, windows going on,
            the baseline unchanged and no restart; the latest status."""
            done = int(watcher.last()[2]['windows_analysed'])
            s.play(3.0)
            st = watcher.wait(lambda h: _count(h, reason) >= at_least
                              and int(h[2]['windows_analysed']) >= done + 3, 20)
            assert st, (reason, watcher.last(), diag.output()[-3000:])
            levels = {h[0] for h in watcher.since(since)}
            assert levels == {'ERROR'}, (reason, levels, diag.output()[-3000:])
            assert mode_values(st[2], 'baseline_hz') == base, (reason, st[2])
            assert int(st[2]['stream_restarts']) == 0, (reason, st[2])
            assert 'crack suspected' in st[1] and 'relearned' not in diag.output()
            return st

        # one 100-row block with half the stream's spacing, then the stream as before
        since = time.monotonic()
        odd = s.take(100)
        odd[:, 0] = odd[0, 0] + np.arange(100) / (2 * FS)
        s.t = odd[0, 0]            # the stream goes on where the odd block began
        s.send(odd)
        st = still_error(since, 'rate_mismatch', 1)
        assert _count(st, 'rate_mismatch') == 1

        # 1.5 s blocks, each sent twice: the second copies refused, nothing analysed twice
        since = time.monotonic()
        for _ in range(4):
            block = s.take(3000)
            s.send(block)
            s.send(block)
            time.sleep(1.5 / RTF)
        st = still_error(since, 'duplicate_block', 4)
        assert _count(st, 'duplicate_block') == 4

        # finite 1e300 samples: their spectra overflow; skipped as a gap, never a rebuild
        since = time.monotonic()
        huge = s.take(100)
        huge[:, 1:] = 1e300
        s.send(huge)
        st = still_error(since, 'numeric_overflow', 1)
        assert _count(st, 'numeric_overflow') >= 1 and 'analysis_error' not in st[2]

        # the stream changes to 4 kHz for good: refused until it lasted, then re-derived
        since = time.monotonic()
        s.crack(fs=2 * FS, duration_s=30.0)
        s.play(2.0)
        st = still_error(since, 'rate_mismatch', 2)
        st = watcher.wait(lambda h: int(h[2]['sample_rate_changes']) == 1
                          and float(h[2]['config_sample_rate_hz']) > 3900.0, 20)
        assert st, watcher.last()
        assert abs(float(st[2]['input_rate_hz']) - 2 * FS) < 4.0
        done = int(st[2]['windows_analysed'])
        s.play(6.0)
        st = watcher.wait(lambda h: int(h[2]['windows_analysed']) >= done + 5, 20)
        assert st, watcher.last()
        assert {h[0] for h in watcher.since(since)} == {'ERROR'}
        assert mode_values(st[2], 'baseline_hz') == base
        # the cracked modes at the new rate: within 4 % (a 5 s window of the 3 % damped
        # lowest mode scatters by 2 %), the healthy ones being 8.7 % away
        seen = mode_values(st[2])
        assert len(seen) >= 2 and all(np.min(np.abs(MODES_HZ * DROP - f)) / f < 0.04
                                      for f in seen.values()), seen
        print('\nstream: ERROR kept through a half-spacing block, 4 duplicated 1.5 s blocks, '
              'a 1e300 block and 2 -> 4 kHz; counts '
              + ', '.join(f'{k}={v}' for k, v in sorted(st[2].items())
                          if k.startswith('bad_input') and v != '0'))
    finally:
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-4000:])
    assert diag.alive() and diag.stop() == 0


def test_joint_state_bad_samples_are_dropped_one_by_one(node_process, ros_node):
    """100 bad JointState messages among 1500 good ones: 100 counts, every good sample
    kept (30 batches of 50 analysed as blocks), none of their batches lost. Paced at
    0.6x real time: a loaded machine loses messages of faster JointState streams in DDS
    (they would show as time gaps, not as bad input)."""
    from sensor_msgs.msg import JointState
    joints = ['a', 'b', 'c']
    diag = node_process('diagnostics', params={
        'input_type': 'joint_state', 'joint_names': joints,
        'window_s': 5.0, 'publish_period_s': 0.25, 'stale_timeout_s': 20.0},
        ros_args=['-r', 'joint_states:=/js/joint_states'])
    watcher = StatusWatcher(ros_node)
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    pub = ros_node.create_publisher(JointState, '/js/joint_states',
                                    QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    assert wait_for(lambda: pub.get_subscription_count() > 0, 30), diag.output()
    fs = 500.0
    _, y, _ = simulate(MODES_HZ / 4, 3.0, fs, n_out=3, noise_rel=0.05, seed=4)

    def msg(t_s, row):
        m = JointState(name=joints, position=[float(v) for v in row])
        m.header.stamp = seconds_to_time(EPOCH + t_s)
        return m
    expected = {'non_finite': 0, 'non_monotonic_time': 0}
    wall0 = time.monotonic()
    for k, row in enumerate(y):
        t_s = k / fs
        good = msg(t_s, row)
        pub.publish(good)
        if k % 15 == 10 and sum(expected.values()) < 100:
            kind = (k // 15) % 3
            if kind == 0:                    # no finite position (stamped between samples)
                pub.publish(msg(t_s + 0.5 / fs, [np.nan, np.nan, np.inf]))
                expected['non_finite'] += 1
            elif kind == 1:                  # the same message again: a duplicate stamp
                pub.publish(good)
                expected['non_monotonic_time'] += 1
            else:                            # stamped 0.3 s back
                pub.publish(msg(t_s - 0.3, row))
                expected['non_monotonic_time'] += 1
        if k % 10 == 9:
            delay = wall0 + (k + 1) / fs / 0.6 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    assert sum(expected.values()) == 100
    try:
        st = watcher.wait(lambda h: all(_count(h, r) >= n for r, n in expected.items())
                          and int(h[2]['blocks_received']) >= len(y) // 50, 30)
        assert st, (expected, ', '.join(f'{k}={v}' for k, v in watcher.last()[2].items()
                                        if k.startswith(('bad_input', 'blocks', 'time_gaps'))))
        time.sleep(1.0)
        kv = watcher.last()[2]
        assert {r: _count(watcher.last(), r) for r in expected} == expected, kv
        assert int(kv['blocks_received']) == len(y) // 50, kv        # no batch lost
        assert int(kv['stream_restarts']) == 0 and int(kv['bad_input_rate_mismatch']) == 0
        assert abs(float(kv['input_rate_hz']) - fs) < 1.0, kv
    finally:
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-3000:])
    assert diag.alive() and diag.stop() == 0


def test_huge_blocks_are_refused_and_memory_stays_flat(node_process, ros_node):
    """Blocks of 10^6 rows x 5 columns (40 MB), above max_block_values: refused and
    counted before any copy; resident memory after each round of them stays where the
    first round left it (they were queued for the analysis, up to queue_mb)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    diag = node_process('diagnostics', params={**DIAG, 'publish_period_s': 0.25},
                        ros_args=['-r', '__ns:=/hb'])
    watcher = StatusWatcher(ros_node, 'hb/diagnostics: modal tracking')
    pub = ros_node.create_publisher(Float64MultiArray, '/hb/gearbox/vibration',
                                    QoSProfile(depth=4, reliability=ReliabilityPolicy.RELIABLE))
    assert wait_for(lambda: pub.get_subscription_count() > 0, 30), diag.output()
    assert watcher.wait(lambda h: True, 30)
    rows = 1_000_000
    table = np.random.default_rng(0).normal(size=(rows, len(NAMES)))
    table[:, 0] = 1000.0 + np.arange(rows) / FS
    msg = table_to_msg(table, NAMES)
    rss = [rss_mb(diag.proc.pid)]
    sent = 0
    try:
        for _ in range(4):
            for _ in range(2):
                pub.publish(msg)
                sent += 1
                time.sleep(0.5)
            st = watcher.wait(lambda h: _count(h, 'block_too_large') >= sent, 30)
            assert st, (sent, watcher.last(), diag.output()[-2000:])
            time.sleep(0.5)
            rss.append(rss_mb(diag.proc.pid))
        print('\nhuge blocks (40 MB each, 2 a round): diagnostics RSS (MB) '
              + ' -> '.join(f'{r:.0f}' for r in rss))
        assert _count(watcher.last(), 'block_too_large') == sent
        assert int(watcher.last()[2]['blocks_received']) == 0
        assert rss[-1] - rss[1] < 15.0, rss            # 3 more rounds: (almost) nothing more
        assert max(rss) - rss[0] < 120.0, rss          # one message's buffers at most
    finally:
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-2000:])
    assert diag.alive() and diag.stop() == 0
