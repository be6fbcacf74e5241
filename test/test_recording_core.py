"""Recording core without DDS: the files we write, read back by independent readers
(rosbags, the mcap library's ROS 2 decoder), and damaged files."""
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from cm_base.messages import make_status, seconds_to_time, table_to_msg
from recording import ros_qos as qosmod
from recording import typesupport
from recording_support import plain

from recording.errors import BagError, NotABagError
from recording.reader import BagReader
from recording.split_writer import SplitBagWriter
from recording.writer import BagWriter

COLUMNS = ['time', 'input_torque', 'sun', 'planet_1', 'carrier']
T0_NS = 1_700_000_000 * 10 ** 9


def sample_messages(n=30):
    """(topic, msg, log_time_ns) of four types, interleaved, log times increasing."""
    rng = np.random.default_rng(7)
    out = []
    for i in range(n):
        t = T0_NS + i * 10_000_000
        table = rng.standard_normal((20, len(COLUMNS)))
        table[:, 0] = i * 0.01 + np.arange(20) * 5e-4
        out.append(('/gearbox/vibration', table_to_msg(table, COLUMNS), t))
        if i % 3 == 0:
            # effort filled: after an empty trailing float64[] Fast-CDR leaves 4 bytes
            # of alignment that rosbags' strict size check rejects (ROS itself reads it)
            js = JointState(name=['sun', 'carrier'], position=[float(i), -float(i)],
                            velocity=[0.5 * i, 0.25], effort=[0.0, 1.0])
            js.header.stamp = seconds_to_time(t / 1e9)
            out.append(('/gearbox/joint_states', js, t + 1000))
        if i % 10 == 0:
            da = DiagnosticArray(status=[make_status('gearbox: modes', 'gb1', 'WARN', 'shift',
                                                     {'shift_pct': f'{-i * 0.1:.2f}'})])
            out.append(('/diagnostics', da, t + 2000))
        out.append(('/clock', Clock(clock=seconds_to_time(t / 1e9)), t + 3000))
    return out


def write_bag(path, messages, **kw):
    w = BagWriter(str(path), **kw)
    for topic, msg, t in messages:
        w.write_message(topic, msg, t, t - 500)
    w.close()
    return w


def test_schema_text_is_rosbag2_ros2msg():
    text = typesupport.message_definition('diagnostic_msgs/msg/DiagnosticArray')
    share = Path(os.environ['AMENT_PREFIX_PATH'].split(os.pathsep)[0]) / 'share'
    top = (share / 'diagnostic_msgs/msg/DiagnosticArray.msg').read_text()
    assert text.startswith(top)
    sep = '\n' + '=' * 80 + '\n'
    parts = text.split(sep)
    headers = [p.splitlines()[0] for p in parts[1:]]
    # depth first, dependencies of each type sorted, each type once
    assert headers == ['MSG: diagnostic_msgs/DiagnosticStatus', 'MSG: diagnostic_msgs/KeyValue',
                       'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']
    assert parts[2] == 'MSG: diagnostic_msgs/KeyValue\n' + \
        (share / 'diagnostic_msgs/msg/KeyValue.msg').read_text()
    assert typesupport.type_hash('std_msgs/msg/Float64MultiArray').startswith('RIHS01_')


def test_independent_readers_get_identical_messages(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    msgs = sample_messages()
    path = tmp_path / 'four_types.mcap'
    write_bag(path, msgs)

    with AnyReader([path]) as reader:  # rosbags: its own MCAP parser and CDR decoder
        conns = {c.topic: c for c in reader.connections}
        assert {t: c.msgtype for t, c in conns.items()} == {
            '/gearbox/vibration': 'std_msgs/msg/Float64MultiArray',
            '/gearbox/joint_states': 'sensor_msgs/msg/JointState',
            '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
            '/clock': 'rosgraph_msgs/msg/Clock'}
        got = [(c.topic, ts, reader.deserialize(raw, c.msgtype))
               for c, ts, raw in reader.messages()]
        assert [(t, ts, plain(m)) for t, ts, m in got] == [(t, ts, plain(m)) for t, m, ts in msgs]
        first = got[0][2]
        np.testing.assert_array_equal(np.asarray(first.data).reshape(20, -1),
                                      np.asarray(msgs[0][1].data).reshape(20, -1))
        assert first.layout.dim[1].label == ','.join(COLUMNS)

    # The mcap library's ROS 2 decoder builds its decoder from our schema text alone.
    with open(path, 'rb') as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        header = r.get_header()
        assert header.profile == 'ros2'
        summary = r.get_summary()
        assert summary.statistics.message_count == len(msgs)
        assert len(summary.chunk_indexes) >= 1
        for ch in summary.channels.values():
            assert ch.message_encoding == 'cdr'
            assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
            assert 'offered_qos_profiles' in ch.metadata
            assert summary.schemas[ch.schema_id].encoding == 'ros2msg'
        decoded = [(ch.topic, d) for _, ch, _, d in r.iter_decoded_messages()]
    diag = [d for t, d in decoded if t == '/diagnostics']
    assert diag[1].status[0].values[0].value == '-1.00'
    joints = [d for t, d in decoded if t == '/gearbox/joint_states']
    assert list(joints[2].position) == [6.0, -6.0] and list(joints[2].name) == ['sun', 'carrier']

    ours = list(BagReader(path).read())
    assert [(t, ts) for t, _, ts, _ in ours] == [(t, ts) for t, _, ts in msgs]
    assert [m for _, _, _, m in ours] == [m for _, m, _ in msgs]


def test_qos_yaml_roundtrip_and_rosbags_parse():
    from rosbags.rosbag2.metadata import parse_qos
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    text = qosmod.profiles_to_yaml([latched, qos_profile_sensor_data])
    items = yaml.safe_load(text)
    assert items[0]['durability'] == 'transient_local' and items[1]['reliability'] == 'best_effort'
    parsed = parse_qos(text)
    assert parsed[0].durability.name == 'TRANSIENT_LOCAL' and parsed[1].depth == 5
    back = qosmod.yaml_to_profiles(text)
    assert back[0].durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert back[1].reliability == ReliabilityPolicy.BEST_EFFORT
    # recorder: one best-effort publisher makes the subscription best-effort
    req = qosmod.request_for_offers([latched, qos_profile_sensor_data])
    assert req.reliability == ReliabilityPolicy.BEST_EFFORT
    assert req.durability == DurabilityPolicy.VOLATILE
    assert qosmod.request_for_offers([latched]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    # integer enums (metadata version <= 8) are read too
    old = qosmod.yaml_to_profiles('- {history: 1, depth: 3, reliability: 2, durability: 1, '
                                  'liveliness: 1}')
    assert old[0].reliability == ReliabilityPolicy.BEST_EFFORT and old[0].depth == 3
    with pytest.raises(ValueError):
        qosmod.yaml_to_profiles('- {reliability: sometimes}')


def test_split_bag_folder_is_read_by_rosbags(tmp_path):
    from rosbags.highlevel import AnyReader
    msgs = [m for m in sample_messages(60) if m[0] == '/gearbox/vibration']
    w = SplitBagWriter(tmp_path / 'run', split_size_bytes=5000)
    for topic, msg, t in msgs:
        w.add_topic(topic, 'std_msgs/msg/Float64MultiArray')
        w.write(topic, serialize_message(msg), t)
    w.close()
    folder = tmp_path / 'run'
    files = sorted(p.name for p in folder.glob('*.mcap'))
    assert len(files) > 3 and 'run_0.mcap' in files
    meta = yaml.safe_load((folder / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    assert meta['message_count'] == len(msgs)
    with AnyReader([folder]) as reader:
        assert reader.message_count == len(msgs)
        stamps = [ts for _, ts, _ in reader.messages()]
    assert stamps == [t for _, _, t in msgs]
    ours = BagReader(folder)
    assert [m.log_time_ns for m in ours.messages()] == stamps
    assert ours.info().message_count == len(msgs)


def test_truncated_file_recovers_every_complete_chunk(tmp_path):
    msgs = sample_messages(60)
    path = tmp_path / 'full.mcap'
    w = BagWriter(str(path), chunk_size=20_000)
    for i, (topic, msg, t) in enumerate(msgs):
        w.write_message(topic, msg, t)
    w.close()
    data = path.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:int(len(data) * 0.6)])
    reader = BagReader(cut)
    assert len(reader.recoveries) == 1
    rec = reader.recoveries[0]
    assert 'unfinished' in str(rec) and f'recovered {rec.messages} messages' in str(rec)
    assert 0 < rec.messages < len(msgs) and rec.chunks >= 2
    got = [(m.topic, m.log_time_ns, m.decode()) for m in reader.messages()]
    # a prefix of the recording, in order, identical
    assert got == [(t, ts, m) for t, m, ts in msgs[:len(got)]]
    assert len(got) == rec.messages
    assert reader.info().message_count == rec.messages
    only = list(reader.messages(['/diagnostics']))
    assert [m.log_time_ns for m in only] == [ts for t, _, ts in msgs[:len(got)]
                                             if t == '/diagnostics']


@pytest.mark.parametrize('content, expected', [
    (b'', 'is empty'),
    (b'ROSBAG V2.0\n' + b'x' * 100, 'is not an MCAP file'),
    (b'\x89MCAP0\r\n\x01', 'cut off inside its header'),
])
def test_empty_and_non_mcap_files_raise_one_line(tmp_path, content, expected):
    path = tmp_path / 'bad.mcap'
    path.write_bytes(content)
    with pytest.raises(NotABagError) as err:
        BagReader(path)
    assert expected in str(err.value) and '\n' not in str(err.value)
    with pytest.raises(NotABagError):
        BagReader(tmp_path / 'missing.mcap')


def test_unknown_type_and_bad_compression_are_clear_errors(tmp_path):
    w = BagWriter(str(tmp_path / 'x.mcap'))
    with pytest.raises(typesupport.UnknownTypeError, match='not installed|not in the ament'):
        w.add_topic('/x', 'no_such_pkg/msg/Nothing')
    w.close()
    with pytest.raises(BagError, match='unknown compression'):
        BagWriter(str(tmp_path / 'y.mcap'), compression='bz2')
    assert not (tmp_path / 'y.mcap').exists()     # refused before any file is made


def test_cli_info_and_csv_export(tmp_path, capsys):
    import csv
    from condition_monitoring_sim.cli import main as cm_sim
    msgs = sample_messages(12)
    path = tmp_path / 'cli.mcap'
    write_bag(path, msgs)
    assert cm_sim(['bag', 'info', str(path)]) == 0
    out = capsys.readouterr().out
    assert 'Messages:          %d' % len(msgs) in out
    assert 'Topic: /gearbox/joint_states | Type: sensor_msgs/msg/JointState | Count: 4 | ' \
           'Serialization Format: cdr' in out
    assert 'Duration:          0.110003000s' in out

    table_csv = tmp_path / 'vib.csv'
    assert cm_sim(['bag', 'export', str(path), '--topic', '/gearbox/vibration',
                   '--csv', str(table_csv)]) == 0
    rows = list(csv.reader(table_csv.open()))
    assert rows[0] == COLUMNS  # one row per sample, channel names as header
    want = np.vstack([np.asarray(m.data).reshape(20, -1) for t, m, _ in msgs
                      if t == '/gearbox/vibration'])
    np.testing.assert_array_equal(np.array(rows[1:], dtype=float), want)

    js_csv = tmp_path / 'js.csv'
    assert cm_sim(['bag', 'export', str(path), '--topic', '/gearbox/joint_states',
                   '--csv', str(js_csv)]) == 0
    rows = list(csv.DictReader(js_csv.open()))
    joints = [(m, ts) for t, m, ts in msgs if t == '/gearbox/joint_states']
    assert len(rows) == len(joints)
    assert rows[1]['name.1'] == 'carrier' and float(rows[1]['position.0']) == 3.0
    assert rows[1]['log_time_s'] == f'{joints[1][1] // 10**9}.{joints[1][1] % 10**9:09d}'
    capsys.readouterr()
    assert cm_sim(['bag', 'export', str(path), '--topic', '/nope', '--csv', str(js_csv)]) == 2
    assert 'topic /nope is not in' in capsys.readouterr().err


def test_split_by_duration(tmp_path):
    msgs = [m for m in sample_messages(60) if m[0] == '/gearbox/vibration']  # 10 ms apart
    w = SplitBagWriter(tmp_path / 'dur.mcap', split_duration_ns=100_000_000)
    w.add_topic('/gearbox/vibration', 'std_msgs/msg/Float64MultiArray')
    for topic, msg, t in msgs:
        w.write(topic, serialize_message(msg), t)
    w.close()
    folder = tmp_path / 'dur'
    assert sorted(p.name for p in folder.glob('*.mcap')) == sorted(f'dur_{i}.mcap' for i in range(6))
    for i in range(6):  # each file holds 0.1 s: 10 blocks
        assert BagReader(folder / f'dur_{i}.mcap').info().message_count == 10
    assert [m.log_time_ns for m in BagReader(folder).messages()] == [t for _, _, t in msgs]
