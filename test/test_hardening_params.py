"""Bad parameters to every node, as real processes over real DDS.

At start: a bad ``-p`` value makes the executable exit non-zero with one line
that names the problem, no traceback. At run time: a bad value sent through
the node's SetParameters service (what ``ros2 param set`` does) is refused
with a reason, the parameter keeps its value, and the node keeps publishing
(or recording) afterwards.
"""
import os
import subprocess
import threading
import time

import pytest
from conftest import executable, wait_for
from hardening_support import StatusWatcher, get_parameter, set_parameters

from condition_monitoring_sim.graph import param_text

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE_BAG = os.path.join(ROOT, 'bags', 'sample_gearbox_crack.mcap')

# (executable, -p values, words the one line must contain)
START_CASES = [
    ('gearbox_sim', {'sample_rate_hz': -5.0}, 'sample_rate_hz'),
    ('gearbox_sim', {'sample_rate_hz': 'abc'}, 'sample_rate_hz'),
    ('gearbox_sim', {'n_planets': 1}, 'n_planets'),
    ('gearbox_sim', {'crack_mesh': 'nowhere'}, 'crack mesh'),
    ('gearbox_sim', {'sample_rate_hz': 600.0}, 'sample'),   # below 4x the highest mode
    ('diagnostics', {'method': 'magic'}, 'method'),
    ('diagnostics', {'warn_shift_percent': 9.0}, 'warn_shift_percent'),
    ('diagnostics', {'window_s': 0.0}, 'window_s'),
    ('diagnostics', {'window_s': 'abc'}, 'window_s'),
    ('recorder', {'compression': 'bogus'}, 'compression'),
    ('recorder', {'chunk_size_kb': 1}, 'chunk_size_kb'),
    ('player', {'bag': '/nonexistent/none.mcap'}, 'no such file'),
    ('player', {'bag': SAMPLE_BAG, 'rate': 0.0}, 'rate'),
    ('compactor_sim', {'grid_nx': 5}, 'grid_nx'),
    ('compactor_sim', {'frequency_hz': 'abc'}, 'frequency_hz'),
    ('compactor_sim', {'grid_nx': 20, 'wall_gap_m': 5.0}, 'grid'),
]


@pytest.mark.parametrize('exe,params,words', START_CASES)
def test_bad_value_at_start_exits_with_one_line(exe, params, words):
    cmd = [executable(exe), '--ros-args']
    for k, v in params.items():
        cmd += ['-p', f'{k}:={param_text(v)}']
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    out = (res.stdout + res.stderr).strip()
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert res.returncode != 0, (cmd, out)
    assert 'Traceback' not in out, out
    assert len(lines) == 1 and words.lower() in lines[0].lower(), out


class Counter:
    """Counts messages on a topic received by the test's node."""

    def __init__(self, node, topic, msg_type, qos=10):
        self.n = 0
        self.lock = threading.Lock()
        node.create_subscription(msg_type, topic, self._cb, qos)

    def _cb(self, _msg):
        with self.lock:
            self.n += 1

    def count(self):
        with self.lock:
            return self.n


def _refuse_all(ros_node, node_path, cases, keep_publishing):
    """Each case is refused with a reason; the value is unchanged; the node keeps
    publishing (``keep_publishing()`` returns a count that must keep growing)."""
    for values, words in cases:
        before = {k: get_parameter(ros_node, node_path, k) for k in values}
        ok, reason = set_parameters(ros_node, node_path, **values)
        assert not ok, (node_path, values, 'accepted')
        assert reason.strip() and words.lower() in reason.lower(), (values, reason)
        after = {k: get_parameter(ros_node, node_path, k) for k in values}
        assert after == before, (values, before, after)
    n = keep_publishing()
    assert wait_for(lambda: keep_publishing() > n + 2, 30), (node_path, n, keep_publishing())


def test_gearbox_sim_refuses_bad_runtime_values(node_process, ros_node):
    from std_msgs.msg import Float64MultiArray
    vib = Counter(ros_node, '/hp_gb/gearbox/vibration', Float64MultiArray, 50)
    gear = node_process('gearbox_sim', params={'real_time_factor': 2.0, 'block_size': 500,
                                               'publish_clock': False},
                        ros_args=['-r', '__ns:=/hp_gb'])
    assert wait_for(lambda: vib.count() > 2, 60), gear.output()
    _refuse_all(ros_node, 'hp_gb/gearbox_sim', [
        ({'sample_rate_hz': 50.0}, 'range'),
        ({'sample_rate_hz': 600.0}, 'sample'),          # core: below 4x the highest mode
        ({'sample_rate_hz': 'abc'}, 'type'),
        ({'mesh_stiffness_factor': -1.0}, 'range'),
        ({'block_size': 0}, 'range'),
        ({'n_planets': 4}, 'read-only'),
        ({'crack_mesh': 'nowhere'}, 'crack mesh'),
        ({'mesh_factors': [1.0, 1.0]}, 'mesh'),           # 2N = 6 values needed
        ({'seed': 3}, 'applied at configure'),
    ], vib.count)
    # a valid change still goes through afterwards
    assert set_parameters(ros_node, 'hp_gb/gearbox_sim', mesh_stiffness_factor=0.9)[0]
    assert gear.alive() and gear.stop() == 0, gear.output()[-2000:]


def test_gearbox_sim_refuses_unknown_crack_gear(node_process, ros_node):
    from std_msgs.msg import Float64MultiArray
    vib = Counter(ros_node, '/hp_gb2/gearbox/vibration', Float64MultiArray, 50)
    node_process('gearbox_sim', params={'real_time_factor': 2.0, 'block_size': 500,
                                        'publish_clock': False}, ros_args=['-r', '__ns:=/hp_gb2'])
    assert wait_for(lambda: vib.count() > 2, 60)
    _refuse_all(ros_node, 'hp_gb2/gearbox_sim', [({'crack_gear': 'moon'}, 'gear')], vib.count)


def test_diagnostics_refuses_bad_runtime_values(node_process, ros_node):
    watcher = StatusWatcher(ros_node, name='hp_diag: modal tracking')
    diag = node_process('diagnostics', params={'publish_period_s': 0.2},
                        ros_args=['-r', '__node:=hp_diag'])
    assert watcher.wait(lambda s: s[0] == 'STALE', 60), diag.output()
    _refuse_all(ros_node, 'hp_diag', [
        ({'warn_shift_percent': 10.0}, 'below'),        # above error_shift_percent (5)
        ({'error_shift_percent': 0.1}, 'below'),        # below warn_shift_percent (0.5)
        ({'stale_timeout_s': 0.0}, 'range'),
        ({'window_s': 2.0}, 'applied at configure'),
        ({'method': 'magic'}, 'applied at configure'),
        ({'hardware_id': 5}, 'type'),
    ], lambda: len(watcher.history))
    assert set_parameters(ros_node, 'hp_diag', hardware_id='hp_box')[0]
    assert watcher.wait(lambda s: s[4] == 'hp_box', 20), watcher.last()
    assert diag.alive() and diag.stop() == 0, diag.output()[-2000:]


def _record_with_refusals(ros_node, node_process, tmp_path, cases):
    """A recorder records /hp_rec/ping while ``cases`` are sent to it; returns the
    (refusal results, messages published, payloads read back from the bag)."""
    from recording.reader import BagReader
    from std_msgs.msg import String
    out = tmp_path / 'refused.mcap'
    pub = ros_node.create_publisher(String, '/hp_rec/ping', 100)
    rec = node_process('recorder', params={'topics': ['/hp_rec/ping'], 'output': str(out),
                                           'poll_period_s': 0.2},
                       ros_args=['-r', '__node:=hp_recorder'])
    assert wait_for(lambda: pub.get_subscription_count() > 0, 60), rec.output()
    sent = []

    def send(n):
        for _ in range(n):
            sent.append(f'ping {len(sent)}')
            pub.publish(String(data=sent[-1]))
            time.sleep(0.02)
    send(20)
    results = [(values, set_parameters(ros_node, 'hp_recorder', **values)) for values, _ in cases]
    send(20)
    time.sleep(1.0)
    assert rec.alive(), rec.output()
    assert rec.stop() == 0, rec.output()
    with BagReader(out) as bag:
        got = [m.data for _, _, _, m in bag.read()]
    return results, sent, got


def test_recorder_refuses_bad_runtime_values(node_process, ros_node, tmp_path):
    cases = [({'chunk_size_kb': 1}, 'range'), ({'flush_period_s': 0.0}, 'range'),
             ({'queue_depth': 0}, 'range'), ({'split_size_mb': -1.0}, 'range')]
    results, sent, got = _record_with_refusals(ros_node, node_process, tmp_path, cases)
    for (values, (ok, reason)), (_, words) in zip(results, cases):
        assert not ok and words in reason.lower(), (values, ok, reason)
    assert got == sent   # kept recording: nothing lost before or after the refusals


def test_recorder_refuses_runtime_change_it_cannot_apply(node_process, ros_node, tmp_path):
    """Settings read only at start (output, compression) are refused, not silently ignored."""
    cases = [({'compression': 'bogus'}, ''), ({'output': str(tmp_path / 'other.mcap')}, '')]
    results, sent, got = _record_with_refusals(ros_node, node_process, tmp_path, cases)
    assert got == sent
    for values, (ok, reason) in results:
        assert not ok and reason, (values, ok, reason)


def _player(node_process, ros_node, name):
    from sensor_msgs.msg import JointState
    js = Counter(ros_node, f'/{name}/js', JointState, 50)
    play = node_process('player', params={
        'bag': SAMPLE_BAG, 'loop': True, 'delay_s': 0.0, 'rate': 2.0,
        'topics': ['/gearbox/joint_states'], 'remap': [f'/gearbox/joint_states={"/" + name}/js']},
        ros_args=['-r', f'__node:={name}'])
    assert wait_for(lambda: js.count() > 2, 60), play.output()
    return play, js


def test_player_refuses_bad_runtime_values(node_process, ros_node):
    play, js = _player(node_process, ros_node, 'hp_player')
    _refuse_all(ros_node, 'hp_player', [
        ({'rate': 0.0}, 'range'), ({'rate': 'fast'}, 'type'), ({'queue_depth': 0}, 'range'),
        ({'clock_hz': -1.0}, 'range'), ({'start_offset_s': -5.0}, 'range'),
    ], js.count)
    assert play.alive() and play.stop() == 0, play.output()[-2000:]


def test_player_refuses_runtime_change_it_cannot_apply(node_process, ros_node):
    play, js = _player(node_process, ros_node, 'hp_player2')
    _refuse_all(ros_node, 'hp_player2', [
        ({'bag': '/nonexistent/none.mcap'}, ''), ({'remap': ['garbage']}, ''),
    ], js.count)
    assert play.alive() and play.stop() == 0


def test_compactor_sim_refuses_bad_runtime_values(node_process, ros_node):
    from std_msgs.msg import Float64MultiArray
    state = Counter(ros_node, '/hp_cp/compactor/state', Float64MultiArray, 50)
    comp = node_process('compactor_sim', params={'real_time_factor': 1.0},
                        ros_args=['-r', '__ns:=/hp_cp'])
    assert wait_for(lambda: state.count() > 2, 60), comp.output()
    _refuse_all(ros_node, 'hp_cp/compactor_sim', [
        ({'frequency_hz': 1000.0}, 'range'),
        ({'amplitude_mm': 0.1}, 'amplitude'),          # 0 = off, else 0.3 .. 2.0
        ({'real_time_factor': -1.0}, 'range'),
        ({'grid_nx': 100}, 'applied at configure'),
        ({'smart_mode': 'yes'}, 'type'),
        ({'target_degree_of_compaction': 1.5}, 'range'),
    ], state.count)
    assert comp.alive() and comp.stop() == 0, comp.output()[-2000:]
