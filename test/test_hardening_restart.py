"""Killing and restarting gearbox_sim under a running diagnostics node and recorder.

gearbox_sim is SIGKILLed after diagnostics has learnt its baseline, then
started again with the same parameters. diagnostics must go STALE, then
come back to OK with the baseline it had (baseline_hz KeyValues unchanged:
not re-learnt); the recorder, running all along, has data from before the
kill and after the restart, read back with recording.reader.BagReader and with
rosbags (an independent reader).

Two ways to restart "with the same parameters":
- epoch_s 0 (default: wall time at start) at real_time_factor 1: the new
  stream's stamps continue after the old ones, with a gap;
- a fixed epoch_s (what the scenario runner gives every simulator): the new
  stream starts again at epoch_s, so its time goes back to before the last
  block the node accepted; none of the new stream may be dropped as bad input.
"""
import signal
import time

from conftest import wait_for
from hardening_support import StatusWatcher, is_baseline_ok, mode_values

NS = '/rs'
GEAR = {'real_time_factor': 1.0, 'noise_rel': 0.05, 'publish_clock': True, 'seed': 11,
        'block_size': 250}
DIAG = {'use_sim_time': True, 'window_s': 4.0, 'fast_window_s': 1.0, 'baseline_windows': 3,
        'stale_timeout_s': 2.0, 'publish_period_s': 0.25, 'hardware_id': 'restart_box'}


def _kill_and_restart(node_process, ros_node, gear_params, record_to=None):
    """Baseline, SIGKILL the gearbox, STALE, restart. Returns (watcher, diag, recorder,
    baseline before, wall time of the kill, wall time of the restart)."""
    watcher = StatusWatcher(ros_node, name=NS[1:] + '/diagnostics: modal tracking')
    rec = None
    if record_to is not None:
        rec = node_process('recorder', params={
            'topics': [f'{NS}/gearbox/vibration', f'{NS}/gearbox/true_modes', '/diagnostics'],
            'output': str(record_to), 'poll_period_s': 0.2})
    diag = node_process('diagnostics', params=DIAG, ros_args=['-r', f'__ns:={NS}'])
    gear = node_process('gearbox_sim', params=gear_params, ros_args=['-r', f'__ns:={NS}'])
    st = watcher.wait(is_baseline_ok, 120)
    assert st, (watcher.last(), gear.output()[-2000:], diag.output()[-2000:])
    time.sleep(2.0)   # a few windows past the baseline
    before = watcher.last()
    assert is_baseline_ok(before), before
    kill_wall = time.monotonic()
    gear.proc.send_signal(signal.SIGKILL)
    assert gear.proc.wait(10) == -signal.SIGKILL
    st = watcher.wait(lambda s: s[0] == 'STALE', 30)
    assert st, watcher.last()
    assert diag.alive()
    restart_wall = time.monotonic()
    gear2 = node_process('gearbox_sim', params=gear_params, ros_args=['-r', f'__ns:={NS}'])
    return watcher, diag, gear2, rec, before, kill_wall, restart_wall


def _recovers_with_baseline(watcher, diag, before, restart_wall, timeout_s=90):
    """OK again after the restart, from windows of the new stream (the first status
    after the restart still shows the last result of before), with the baseline of before
    the kill."""
    done_before = int(before[2]['windows_analysed'])

    def recovered():
        after = [h for h in watcher.since(restart_wall) if is_baseline_ok(h)
                 and int(h[2]['windows_analysed']) >= done_before + 3]
        return after[-1] if after else None
    st = wait_for(recovered, timeout_s, 0.2)
    assert st, (watcher.last(), diag.output()[-3000:])
    base_before = mode_values(before[2], 'baseline_hz')
    base_after = mode_values(st[2], 'baseline_hz')
    assert base_before and base_after == base_before, (base_before, base_after)
    # still tracking the same (healthy) modes: shifts tiny
    for i, f in mode_values(st[2]).items():
        assert abs(f - base_before[i]) / base_before[i] < 5e-3, (i, f, base_before)
    assert 'baseline relearned' not in diag.output()
    return st


def test_kill_restart_stale_then_recovers_baseline_and_recorder_keeps_recording(
        node_process, ros_node, tmp_path):
    from rosbags.highlevel import AnyReader
    from recording.reader import BagReader
    bag_path = tmp_path / 'restart.mcap'
    watcher, diag, gear2, rec, before, kill_wall, restart_wall = _kill_and_restart(
        node_process, ros_node, GEAR, record_to=bag_path)
    # wall (monotonic) -> ROS wall time of the recorder's log times
    offset_ns = time.time_ns() - int(time.monotonic() * 1e9)
    kill_ns, restart_ns = (int(w * 1e9) + offset_ns for w in (kill_wall, restart_wall))
    vib = f'{NS}/gearbox/vibration'
    recorded = StatusWatcher(ros_node, name='recorder: bag')
    st = _recovers_with_baseline(watcher, diag, before, restart_wall)
    assert int(st[2]['time_gaps']) >= 1, st[2]       # the restart is seen as a gap
    # The recorder matches the new publisher on its own DDS discovery, which can come
    # seconds after the diagnostics node's: wait for its status to count the new blocks
    # (20 a second) rather than for a fixed time.
    counted = recorded.wait(lambda s: vib in s[2], 10)
    assert counted, (recorded.last(), rec.output()[-2000:])
    at_recovery = int(counted[2][vib])
    assert recorded.wait(lambda s: int(s[2][vib]) >= at_recovery + 30, 30), (
        at_recovery, recorded.last(), rec.output()[-2000:])
    assert gear2.stop() == 0 and diag.stop() == 0
    assert rec.alive() and rec.stop() == 0, rec.output()

    with BagReader(bag_path) as bag:
        assert bag.recoveries == []
        times = [t for topic, _, t, _ in bag.read([vib])]
    n_before = sum(t < kill_ns for t in times)
    n_after = sum(t > restart_ns for t in times)
    print(f'\nrestart: bag has {n_before} vibration blocks before the kill, {n_after} after '
          f'the restart ({len(times)} in all)')
    assert n_before > 20 and n_after > 20, (n_before, n_after, len(times))
    assert at_recovery + 30 <= int(recorded.last()[2][vib]) <= len(times)  # all on disk
    with AnyReader([bag_path]) as bag:
        conns = [c for c in bag.connections if c.topic == vib]
        stamps = [bag.deserialize(raw, c.msgtype).data[0]
                  for c, _, raw in bag.messages(connections=conns)]
        log_times = [t for _, t, _ in bag.messages(connections=conns)]
    assert log_times == times    # the independent reader sees the same messages
    # the data themselves: the first stream's samples, then the new stream's, later in time
    assert len(stamps) == len(times) and sorted(stamps) == stamps


def _fixed_epoch_restart(node_process, ros_node):
    watcher, diag, gear2, _, before, _, restart_wall = _kill_and_restart(
        node_process, ros_node, {**GEAR, 'epoch_s': 1.7e9})
    _recovers_with_baseline(watcher, diag, before, restart_wall, timeout_s=90)
    return watcher.since(restart_wall)


def test_restart_with_fixed_epoch_recovers_baseline_and_loses_no_new_data(node_process, ros_node):
    """Time going back at the restart is a new stream, not bad input: nothing of it dropped."""
    after = _fixed_epoch_restart(node_process, ros_node)
    dropped = max(int(h[2]['bad_input_non_monotonic_time']) for h in after)
    assert dropped == 0, (dropped, after[-1])
