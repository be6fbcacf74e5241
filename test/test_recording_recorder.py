"""The recorder node over real DDS: what it writes is what was published (read back
with rosbags), QoS matched to publishers, clean finish on SIGTERM/SIGINT, and at
most ~1 s lost on SIGKILL."""
import os
import re
import signal
import time
import uuid

import numpy as np
import yaml
from conftest import wait_for
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
from recording_support import plain
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from cm_base.messages import make_status, seconds_to_time, table_to_msg
from recording.reader import BagReader

COLUMNS = ['time', 'input_torque', 'sun', 'carrier']


def _prefix():
    return '/rec_' + uuid.uuid4().hex[:8]


def _wait_recording(proc, topics, timeout_s=30.0):
    def ready():
        out = proc.output()
        return all(re.search(rf'recording {re.escape(t)} \[', out) for t in topics)
    assert wait_for(ready, timeout_s), proc.output()


def _wait_matched(pubs, timeout_s=20.0):
    assert wait_for(lambda: all(p.get_subscription_count() >= 1 for p in pubs), timeout_s)


def test_record_live_graph_read_with_rosbags(ros_node, node_process, tmp_path):
    from rosbags.highlevel import AnyReader
    p = _prefix()
    out = tmp_path / 'live.mcap'
    # A latched (transient-local) topic published before the recorder exists.
    latched_pub = ros_node.create_publisher(
        DiagnosticArray, f'{p}/latched',
        QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    latched = DiagnosticArray(status=[make_status('latched', 'x', 'OK', 'before', {'k': 'v'})])
    latched_pub.publish(latched)

    rec = node_process('recorder', params={'output': str(out), 'poll_period_s': 0.2})
    time.sleep(1.0)  # topics below appear after the recorder started
    # Reliable topics keep their history (transient local, depth 100): a loaded machine may
    # finish matching on the recorder's side after our side, and then nothing is lost.
    kept = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    vib = ros_node.create_publisher(Float64MultiArray, f'{p}/vibration', kept)
    joints = ros_node.create_publisher(JointState, f'{p}/joint_states', qos_profile_sensor_data)
    diag = ros_node.create_publisher(DiagnosticArray, f'{p}/diagnostics', kept)
    clock = ros_node.create_publisher(Clock, f'{p}/clock', kept)
    topics = [f'{p}/{n}' for n in ('vibration', 'joint_states', 'diagnostics', 'clock', 'latched')]
    _wait_recording(rec, topics)
    _wait_matched([vib, joints, diag, clock, latched_pub])
    time.sleep(1.5)  # best-effort joint_states has no history to catch up from

    rng = np.random.default_rng(3)
    sent = {t: [] for t in topics}
    sent[f'{p}/latched'].append(latched)
    for i in range(40):
        m = table_to_msg(rng.standard_normal((50, len(COLUMNS))), COLUMNS)
        vib.publish(m)
        sent[f'{p}/vibration'].append(m)
        if i % 4 == 0:
            js = JointState(name=['sun', 'carrier'], position=[i * 0.1, 2.0],
                            velocity=[1.0, -1.0], effort=[0.5, 0.25])
            js.header.stamp = seconds_to_time(100.0 + i)
            joints.publish(js)
            sent[f'{p}/joint_states'].append(js)
        if i % 10 == 0:
            d = DiagnosticArray(status=[make_status('gb', 'gb1', 'WARN', f'n{i}', {'i': str(i)})])
            diag.publish(d)
            sent[f'{p}/diagnostics'].append(d)
        c = Clock(clock=seconds_to_time(1000.0 + i * 0.01))
        clock.publish(c)
        sent[f'{p}/clock'].append(c)
        time.sleep(0.01)
    time.sleep(1.5)
    assert rec.stop(signal.SIGTERM, timeout_s=20) == 0
    log = rec.output()
    assert 'recorder: wrote' in log and str(out) in log

    reader = BagReader(out)
    assert reader.recoveries == []  # summary written: a complete file
    with AnyReader([out]) as bag:
        conns = {c.topic: c for c in bag.connections if c.topic.startswith(p)}
        assert {t: c.msgtype for t, c in conns.items()} == {
            f'{p}/vibration': 'std_msgs/msg/Float64MultiArray',
            f'{p}/joint_states': 'sensor_msgs/msg/JointState',
            f'{p}/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
            f'{p}/clock': 'rosgraph_msgs/msg/Clock',
            f'{p}/latched': 'diagnostic_msgs/msg/DiagnosticArray'}
        got = {t: [] for t in topics}
        stamps = []
        for c, ts, raw in bag.messages(connections=list(conns.values())):
            got[c.topic].append(bag.deserialize(raw, c.msgtype))
            stamps.append(ts)
    for t in topics:
        assert len(got[t]) == len(sent[t]), t
        assert [plain(m) for m in got[t]] == [plain(m) for m in sent[t]], t
    assert stamps == sorted(stamps)
    # QoS matched to the publishers and recorded as rosbag2 does
    qos = {t.name: yaml.safe_load(t.offered_qos_profiles) for t in reader.topics()}
    assert qos[f'{p}/joint_states'][0]['reliability'] == 'best_effort'
    assert qos[f'{p}/latched'][0]['durability'] == 'transient_local'
    assert qos[f'{p}/vibration'][0]['reliability'] == 'reliable'


def _index(raw):
    return int(np.frombuffer(raw[-8:], dtype='<f8')[0])


def test_sigkill_loses_at_most_the_last_second_sigint_finishes(ros_node, node_process, tmp_path):
    p = _prefix()
    other = f'{p}/not_listed'
    pub_other = ros_node.create_publisher(Float64MultiArray, other, 10)
    for name, sig in (('killed', signal.SIGKILL), ('interrupted', signal.SIGINT)):
        # a topic per run: a killed recorder's subscription lingers in the graph for a while
        topic = f'{p}/{name}'
        pub = ros_node.create_publisher(Float64MultiArray, topic, 100)
        out = tmp_path / f'{name}.mcap'
        split = {'split_size_mb': 0.1} if sig == signal.SIGINT else {}  # -> a bag folder
        rec = node_process('recorder', params={'output': str(out), 'topics': [topic],
                                               'poll_period_s': 0.2, **split})
        first_file = out.parent / name / f'{name}_0.mcap' if split else out
        _wait_recording(rec, [topic])
        _wait_matched([pub])
        # warm up until the recorder demonstrably receives (its first flush grows the file):
        # a subscription can be matched on our side before its side delivers
        assert wait_for(first_file.exists, 10.0)
        size0 = first_file.stat().st_size

        def warm():
            pub.publish(table_to_msg(np.full((1, 2), -1.0), ['time', 'value']))
            time.sleep(0.02)
            return first_file.stat().st_size > size0
        assert wait_for(warm, 30.0, interval_s=0.0)
        sent_at = []
        t_end = time.monotonic() + 3.0
        i = 0
        while time.monotonic() < t_end:
            pub.publish(table_to_msg(np.full((100, 2), float(i)), ['time', 'value']))
            pub_other.publish(table_to_msg(np.zeros((1, 1)), ['x']))
            sent_at.append(time.monotonic())
            i += 1
            time.sleep(0.01)
        t_stop = time.monotonic()
        if sig == signal.SIGKILL:
            rec.proc.send_signal(signal.SIGKILL)
            rec.proc.wait(10)
        else:
            time.sleep(1.0)
            assert rec.stop(sig, timeout_s=20) == 0
        reader = BagReader(out.parent / name if split else out)
        assert [t.name for t in reader.topics()] == [topic]  # only the listed topic
        idx = [i for i in (_index(m.data) for m in reader.messages()) if i >= 0]
        assert idx == list(range(len(idx)))  # a gap-free prefix, in order
        if sig == signal.SIGKILL:
            assert len(reader.recoveries) == 1 and 'unfinished' in str(reader.recoveries[0])
            # everything published more than ~1 s (+ scheduling slack) before the kill is there
            old_enough = sum(1 for t in sent_at if t < t_stop - 1.5)
            assert len(idx) >= old_enough, (len(idx), old_enough, len(sent_at))
            assert len(idx) > 0
        else:
            assert reader.recoveries == []
            assert len(idx) == len(sent_at)
            # split by size: a rosbag2 bag folder that rosbags reads as one bag
            from rosbags.highlevel import AnyReader
            folder = out.parent / name
            assert len(list(folder.glob('*.mcap'))) >= 3
            with AnyReader([folder]) as bag:
                assert bag.message_count == sum(1 for _ in reader.messages())


def test_use_sim_time_log_times_follow_clock(ros_node, node_process, tmp_path):
    from rosgraph_msgs.msg import Clock as ClockMsg
    p = _prefix()
    out = tmp_path / 'sim.mcap'
    clock_pub = ros_node.create_publisher(ClockMsg, '/clock', 10)
    rec = node_process('recorder', params={'output': str(out), 'topics': [f'{p}/data'],
                                           'use_sim_time': True, 'poll_period_s': 0.2})
    time.sleep(1.0)  # no /clock yet: discovery must still run (wall-clock timers)
    pub = ros_node.create_publisher(Float64MultiArray, f'{p}/data', 10)
    _wait_recording(rec, [f'{p}/data'])
    _wait_matched([pub])
    time.sleep(0.5)
    pub.publish(table_to_msg(np.zeros((1, 1)), ['before_clock']))  # held until /clock
    time.sleep(0.3)
    wait_for(lambda: clock_pub.get_subscription_count() >= 1, 10.0)
    for i in range(1, 11):
        clock_pub.publish(ClockMsg(clock=seconds_to_time(5000.0 + i)))
        time.sleep(0.05)
        pub.publish(table_to_msg(np.full((1, 1), float(i)), ['x']))
        time.sleep(0.05)
    time.sleep(1.5)
    assert rec.stop(signal.SIGINT, timeout_s=20) == 0
    msgs = list(BagReader(out).messages())
    assert len(msgs) == 11
    stamps = [m.log_time_ns / 1e9 for m in msgs]
    assert all(5001.0 <= s <= 5010.0 for s in stamps), stamps  # sim time, not wall time
    assert stamps == sorted(stamps)
    assert abs(stamps[1] - 5001.0) < 1e-6  # the block after /clock 5001 is stamped 5001


def test_quiet_domain_never_picks_an_excluded_one():
    from recording.make_sample import quiet_domain
    own = int(os.environ['ROS_DOMAIN_ID'])     # the one probe lands on this worker's domain
    for _ in range(3):
        assert quiet_domain(tries=1, listen_s=0.05, exclude=set(range(1, 102)) - {own}) == own


def test_make_sample_records_real_gearbox(tmp_path, monkeypatch):
    from conftest import session_domain_ids
    from recording.make_sample import make_sample, quiet_domain
    # it records the global /clock: keep other test sessions on this machine out of it, and
    # this session's other workers, whose domains are theirs even between two tests
    monkeypatch.setenv('ROS_DOMAIN_ID', str(quiet_domain(exclude=session_domain_ids())))
    out = tmp_path / 'sample.mcap'
    # short: 1 s healthy, 1 s cracked; make_sample checks blocks, gaps and the crack itself
    info, log = make_sample(str(out), duration_s=2.0, crack_at_s=1.0)
    assert info.message_count > 0 and 'recorder: wrote' in log
    counts = {t.name: t.count for t in info.topics}
    assert counts['/gearbox/vibration'] == 100
    # log times are the recorder's sim clock at receipt: blocks before its /clock matched
    # share the first /clock time, so the span can be a checkpoint (0.2 s) short
    assert 1.5 < info.duration_s < 2.05


def test_sigkill_then_cm_sim_bag_recover_opens_in_rosbags(ros_node, node_process, tmp_path):
    """A recorder killed mid-stream: its start-up line and /diagnostics name the earlier
    unfinished file and the command; one `cm_sim bag recover` makes the new one readable by
    rosbags, and it holds every block a live subscriber saw except at most the last 1 s."""
    import subprocess
    from pathlib import Path
    from conftest import executable
    from rclpy.qos import ReliabilityPolicy
    from rosbags.highlevel import AnyReader
    from cm_base.messages import msg_to_table
    p = _prefix()
    topic = f'{p}/vibration'
    # an earlier recording in the same folder whose writer was killed (no footer)
    earlier = tmp_path / 'earlier.mcap'
    earlier.write_bytes(b'\x89MCAP0\r\n' + b'\x01' * 40)
    statuses = []
    ros_node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: statuses.extend(s for s in m.status if s.hardware_id == 'recorder'), 50)
    out = tmp_path / 'killed.mcap'
    rec = node_process('recorder', params={'output': str(out), 'topics': [topic],
                                           'poll_period_s': 0.2})
    hint = f'cm_sim bag recover {earlier}'
    assert wait_for(lambda: hint in rec.output(), 30.0), rec.output()
    line = next(ln for ln in rec.output().splitlines() if f'recording to {out}' in ln)
    assert hint in line and 'WARN' in line

    def warned():
        return [s for s in statuses if s.values and any(
            kv.key == 'output' and kv.value == str(out) for kv in s.values)]
    assert wait_for(warned, 20.0)
    st = warned()[-1]
    assert st.level == b'\x01' and hint in st.message
    assert {kv.key: kv.value for kv in st.values}['recover'] == hint

    pub = ros_node.create_publisher(Float64MultiArray, topic,
                                    QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE))
    live = []   # (block index, its stream time) as a live subscriber saw them
    ros_node.create_subscription(
        Float64MultiArray, topic,
        lambda m: live.append(tuple(msg_to_table(m)[0][0, :2])), 200)
    _wait_recording(rec, [topic])
    assert wait_for(lambda: pub.get_subscription_count() >= 2, 20.0)
    rate_hz, block = 100.0, 100   # 100 blocks/s of 100 samples: a 10 kHz vibration stream
    t0 = time.monotonic()
    i = 0
    # warm up until the recorder has demonstrably written blocks, then stream 3 s more
    size0 = out.stat().st_size
    stop_at = None
    while stop_at is None or time.monotonic() < stop_at:
        t = i / rate_hz
        table = np.column_stack([np.full(block, float(i)), t + np.arange(block) / 1e4,
                                 np.sin(2 * np.pi * 120.0 * (t + np.arange(block) / 1e4))])
        pub.publish(table_to_msg(table, ['block', 'time', 'value']))
        i += 1
        if stop_at is None and out.stat().st_size > size0:
            stop_at = time.monotonic() + 3.0
        assert time.monotonic() - t0 < 60.0, 'the recorder never wrote a block'
        time.sleep(max(0.0, t0 + i / rate_hz - time.monotonic()))
    rec.proc.send_signal(signal.SIGKILL)   # mid-stream: publishing goes on until here
    rec.proc.wait(10)
    killed_at_stream_s = (i - 1) / rate_hz
    wait_for(lambda: len(live) >= i, 5.0)   # the live subscriber's last blocks arrive
    before = out.read_bytes()
    # a recorder restarted on the same path refuses to truncate the killed recording
    again = subprocess.run([executable('recorder'), '--ros-args', '-p', f'output:={out}'],
                           capture_output=True, text=True, timeout=60)
    assert again.returncode != 0 and out.read_bytes() == before
    assert 'unfinished recording' in again.stderr and 'Traceback' not in again.stderr

    res = subprocess.run([executable('cm_sim'), 'bag', 'recover', str(out)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    fixed = tmp_path / 'killed.recovered.mcap'
    assert f'recovered {out} -> {fixed}' in res.stdout and 'lost:' in res.stdout
    assert out.read_bytes() == before   # the input is never modified
    with AnyReader([Path(fixed)]) as bag:
        got = [tuple(np.asarray(bag.deserialize(raw, c.msgtype).data)[[0, 1]])
               for c, _, raw in bag.messages()]
    blocks = [int(b) for b, _ in got]
    assert blocks == list(range(len(blocks)))   # a gap-free prefix of the stream, in order
    seen = sorted(live)
    assert [int(b) for b, _ in seen[:len(blocks)]] == blocks
    lost_s = seen[-1][1] - got[-1][1]           # stream time the live subscriber had extra
    print(f'SIGKILL + recover: {len(blocks)} of {len(seen)} blocks, lost {lost_s:.3f} s')
    assert 0.0 <= lost_s <= 1.0, (lost_s, len(blocks), len(seen), killed_at_stream_s)
    assert len(blocks) >= 2 * rate_hz           # the 3 s stream is mostly there
