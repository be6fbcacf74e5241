"""The player node over real DDS: contents, order and timing at rate 1 and 10, /clock
driving a use_sim_time node, a bag from the mcap library's own ROS 2 writer, and one
clear line for bad files (damaged, not MCAP, not ROS 2 data) from the player and from
``cm_sim bag info``."""
import subprocess
import threading
import time
import uuid

import numpy as np
import pytest
import rclpy
from conftest import executable, wait_for
from rclpy.parameter import Parameter
from recording_support import MCAP_OPTIONS, plain, variant_messages, write_variant
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from condition_monitoring_sim.cli import main as cm_sim
from cm_base.messages import table_to_msg
from recording.writer import BagWriter

T0_NS = 1_750_000_000 * 10 ** 9
# Irregular spacing (s) so that timing is really reproduced, not just the mean rate.
GAPS_S = [0.05, 0.02, 0.08, 0.05, 0.03, 0.07] * 6
# Start playing once the test's subscribers are matched (a loaded machine discovers slowly).
MATCHED = ('wait_subscribers_s:=30.0', 'delay_s:=0.5')


def _make_bag(path, vib_topic, joint_topic, stretch=1):
    """Blocks at GAPS_S x ``stretch`` intervals, joint states on every third."""
    w = BagWriter(str(path))
    sent, t = [], T0_NS
    for i, gap in enumerate(GAPS_S):
        t += int(gap * 1e9) * stretch
        m = table_to_msg(np.full((10, 2), float(i)), ['time', 'value'])
        w.write_message(vib_topic, m, t)
        sent.append((vib_topic, m, t))
        if i % 3 == 0:
            js = JointState(name=['sun'], position=[float(i)], velocity=[0.0], effort=[1.0])
            w.write_message(joint_topic, js, t + 1000)
            sent.append((joint_topic, js, t + 1000))
    w.close()
    return sent


class Collector:
    """Subscriptions that keep (receive time s, message) per topic. The time is the
    middleware's receive stamp, so the test's own executor lag does not count."""

    def __init__(self, node, topics_types):
        self.got = {t: [] for t, _ in topics_types}
        self._subs = [node.create_subscription(cls, t, self._cb(t), 100)
                      for t, cls in topics_types]

    def _cb(self, topic):
        def on_msg(msg, info):
            self.got[topic].append((info['received_timestamp'] / 1e9, msg))
        return on_msg


def _play(bag, *ros_params, timeout_s=60):
    cmd = [executable('player'), str(bag), '--ros-args']
    for p in ros_params:
        cmd += ['-p', p]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.parametrize('rate', [1.0, 10.0])
def test_replay_contents_order_timing(ros_node, tmp_path, rate):
    p = '/play_' + uuid.uuid4().hex[:8]
    vib, joints = f'{p}/vibration', f'{p}/joint_states'
    # the bag is `rate` times longer, so the wall-clock spacing is the same at both rates
    sent = _make_bag(tmp_path / 'timed.mcap', vib, f'{p}/recorded_joints', stretch=int(rate))
    # remapping: the joints are played on a new name
    col = Collector(ros_node, [(vib, Float64MultiArray), (joints, JointState)])
    res = _play(tmp_path / 'timed.mcap', f'rate:={rate}', *MATCHED,
                f'remap:=[{p}/recorded_joints={joints}]')
    assert res.returncode == 0, res.stderr
    want_vib = [m for t, m, _ in sent if t == vib]
    want_js = [m for t, m, _ in sent if t != vib]
    assert wait_for(lambda: len(col.got[vib]) >= len(want_vib) and
                    len(col.got[joints]) >= len(want_js), 10.0)
    assert [plain(m) for _, m in col.got[vib]] == [plain(m) for m in want_vib]  # content + order
    assert [plain(m) for _, m in col.got[joints]] == [plain(m) for m in want_js]
    rx = np.array([t for t, _ in col.got[vib]])
    rec = (np.array([t for tp, _, t in sent if tp == vib]) - T0_NS) / 1e9
    # Each message due at (its log time - first) / rate after the first one's arrival.
    # Robust to the odd sample a loaded machine repairs late (DDS heartbeat): most
    # messages must be on schedule, and the schedule's slope must be 1 / rate.
    expected = (rec - rec[0]) / rate
    offset = np.median(rx - expected)
    on_time = np.abs(rx - offset - expected) < 0.02
    assert np.mean(on_time) >= 0.8, np.round(rx - offset - expected, 4)
    slope = np.polyfit(expected[on_time], rx[on_time], 1)[0]
    assert abs(slope - 1.0) < 0.1, slope


def test_clock_drives_use_sim_time_node(rclpy_context, tmp_path):
    from rclpy.executors import SingleThreadedExecutor
    p = '/clk_' + uuid.uuid4().hex[:8]
    sent = _make_bag(tmp_path / 'clock.mcap', f'{p}/vibration', f'{p}/joints')
    node = rclpy.create_node('sim_time_follower_' + uuid.uuid4().hex[:6],
                             parameter_overrides=[Parameter('use_sim_time', value=True)])
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    thread = threading.Thread(target=ex.spin, daemon=True)
    thread.start()
    samples = []
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            samples.append(node.get_clock().now().nanoseconds)
            time.sleep(0.05)
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        # a best-effort /clock subscription (rclpy's time source) matches slowly on a loaded
        # machine, and what is published before it matched is gone
        res = _play(tmp_path / 'clock.mcap', 'clock_hz:=50.0', 'delay_s:=4.0')
        assert res.returncode == 0, res.stderr
        time.sleep(0.3)
    finally:
        stop.set()
        sampler.join(2)
        ex.shutdown(timeout_sec=2)
        node.destroy_node()
    end_ns = max(t for _, _, t in sent)
    followed = [s for s in samples if s > 0]
    assert followed, 'the use_sim_time node never received /clock'
    assert all(T0_NS <= s <= end_ns for s in followed)
    assert followed == sorted(followed) and followed[-1] - followed[0] > 0.5 * 1e9
    assert followed[-1] == end_ns  # the final /clock is the bag's end time


def test_bag_from_mcap_ros2_writer_plays(ros_node, tmp_path):
    from mcap_ros2.writer import Writer
    topic = '/m2_' + uuid.uuid4().hex[:8] + '/chatter'
    path = tmp_path / 'mcap_ros2.mcap'
    with open(path, 'wb') as f:
        w = Writer(f)
        schema = w.register_msgdef('std_msgs/msg/String', 'string data\n')
        for i in range(20):
            w.write_message(topic, schema, {'data': f'hello {i}'}, log_time=T0_NS + i * 20_000_000,
                            publish_time=T0_NS + i * 20_000_000)
        w.finish()
    got = []
    ros_node.create_subscription(String, topic, lambda m: got.append(m.data), 10)
    res = _play(path, *MATCHED)
    assert res.returncode == 0, res.stderr
    assert wait_for(lambda: len(got) >= 20, 10.0)
    assert got == [f'hello {i}' for i in range(20)]


def _bad_files(tmp_path):
    good = tmp_path / 'good.mcap'
    _make_bag(good, '/bad/v', '/bad/j')
    data = good.read_bytes()
    files = {'truncated': data[:len(data) // 2], 'empty': b'',
             'not_mcap': b'%PDF-1.4 definitely not a bag\n' * 20}
    for name, content in files.items():
        (tmp_path / f'{name}.mcap').write_bytes(content)
    # a valid MCAP file, but JSON messages: no ROS 2 reader can play it
    write_variant(tmp_path / 'non_ros.mcap', {k: True for k in MCAP_OPTIONS},
                  variant_messages(5), message_encoding='json', schema_encoding='jsonschema')
    return {name: tmp_path / f'{name}.mcap' for name in [*files, 'non_ros']}


def test_bad_files_give_one_clear_line(tmp_path, capsys):
    for name, path in _bad_files(tmp_path).items():
        code = cm_sim(['bag', 'info', str(path)])
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and 'Traceback' not in err[0], err
        res = _play(path, 'delay_s:=0.0', 'rate:=100.0')
        lines = [ln for ln in res.stderr.splitlines() if ln.startswith('player:')]
        assert len(lines) == 1 and 'Traceback' not in res.stderr, res.stderr
        if name == 'truncated':  # recovered part: a warning, the rest still usable
            assert code == 0 and 'unfinished' in err[0] and 'recovered' in err[0]
            assert res.returncode == 0 and 'unfinished' in lines[0]
        else:
            assert code == 2 and err[0].startswith('cm_sim bag: error:')
            assert res.returncode == 2 and lines[0].startswith('player: error:')
            assert {'empty': 'empty', 'not_mcap': 'not an MCAP file',
                    'non_ros': "message encoding 'json'"}[name] in lines[0]


def test_loop_and_start_offset(ros_node, tmp_path):
    p = '/loop_' + uuid.uuid4().hex[:8]
    vib = f'{p}/vibration'
    sent = _make_bag(tmp_path / 'loop.mcap', vib, f'{p}/joints')
    start_ns = min(t for _, _, t in sent)
    # from 1 s into the bag: only the blocks logged at or after start + 1 s
    want = [int(m.data[0]) for t, m, ts in sent if t == vib and ts >= start_ns + 10 ** 9]
    got = []
    ros_node.create_subscription(Float64MultiArray, vib, lambda m: got.append(int(m.data[0])), 100)
    proc = subprocess.Popen([executable('player'), str(tmp_path / 'loop.mcap'), '--ros-args',
                             '-p', 'loop:=true', '-p', 'start_offset_s:=1.0', '-p', 'rate:=4.0',
                             '-p', f'topics:=[{vib}]', '-p', MATCHED[0], '-p', MATCHED[1]],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for(lambda: len(got) >= 3 * len(want), 30.0), got
    finally:
        proc.send_signal(2)
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert got[:3 * len(want)] == want * 3  # the offset part, again and again, in order
