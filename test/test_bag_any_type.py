"""Bags of message types that are not installed here (issue 33, item 2): ``cm_sim bag
info``, ``bag export`` (CSV and Parquet) and ``analyze --topic --fields`` decode them from
the schemas the bag carries.

The bag is written in the test by the mcap library's own ROS 2 writer (its dynamic CDR
encoder, independent of the reader under test) with a made-up IMU-shaped type: nested
structs, a fixed array, a variable array, a string, a header stamp.
"""
import csv

import numpy as np
import pytest
from mcap_ros2.writer import Writer as Ros2Writer

from condition_monitoring_sim.cli import main as cm_sim
from diagnostics.synthetic import simulate
from recording import typesupport

TYPE = 'acme_probe/msg/ProbeSample'
SCHEMA = '''# a made-up IMU-shaped sample: not a package of this environment
std_msgs/Header header
acme_probe/Axes linear_acceleration
Axes angular_velocity
float64[4] position
float32[] extra
string label
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: acme_probe/Axes
float64 x
float64 y
float64 z
'''
TOPIC = '/probe/sample'
RATE_HZ = 1000.0
MODES_HZ = (23.0, 61.0)
T0_NS = 1_760_000_000 * 10 ** 9


def _message(i, ax, ay):
    stamp_ns = T0_NS + i * 1_000_000
    return {'header': {'stamp': {'sec': stamp_ns // 10 ** 9, 'nanosec': stamp_ns % 10 ** 9},
                       'frame_id': 'probe_link'},
            'linear_acceleration': {'x': float(ax), 'y': float(ay), 'z': 9.81},
            'angular_velocity': {'x': 0.5 * i, 'y': -1.0, 'z': 0.25},
            'position': [float(i), 2.0, 3.0, 4.0 + i],
            'extra': [0.5] * (i % 3),     # 0, 1 or 2 elements: columns some rows lack
            'label': f'sample {i}'}


def _write(path, samples, log_jitter_ns=0):
    """One message per row of ``samples`` (n, 2): linear_acceleration x, y; log times
    arrive after the stamps (a transport delay), so header.stamp must be the clock."""
    rng = np.random.default_rng(4)
    with open(path, 'wb') as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef(TYPE, SCHEMA)
        for i, (ax, ay) in enumerate(samples):
            stamp = T0_NS + i * 1_000_000
            log = stamp + 3_000_000 + int(rng.integers(0, log_jitter_ns + 1))
            writer.write_message(TOPIC, schema, _message(i, ax, ay), log_time=log,
                                 publish_time=log)
        writer.finish()
    return path


@pytest.fixture(scope='module')
def small_bag(tmp_path_factory):
    return _write(tmp_path_factory.mktemp('anytype') / 'probe.mcap',
                  [(0.1 * i, -0.2 * i) for i in range(7)])


@pytest.fixture(scope='module')
def modal_bag(tmp_path_factory):
    """40 s at 1 kHz of two responses of a two-mode system to white noise, log times
    jittered by up to 2 ms (the header stamps are exact)."""
    _, y, _ = simulate(MODES_HZ, 40.0, RATE_HZ, gamma_per_s=1.5, n_out=2, noise_rel=0.02,
                       seed=5)
    return _write(tmp_path_factory.mktemp('anytype') / 'modal.mcap', y, log_jitter_ns=2_000_000)


def test_the_type_is_not_installed():
    with pytest.raises(typesupport.UnknownTypeError):
        typesupport.message_class(TYPE)


def test_info_lists_the_uninstalled_type(small_bag, capsys):
    assert cm_sim(['bag', 'info', str(small_bag)]) == 0
    out = capsys.readouterr().out
    assert f'Topic: {TOPIC} | Type: {TYPE} | Count: 7 | Serialization Format: cdr' in out
    assert 'Messages:          7' in out


def test_export_csv_flattens_with_dotted_names(small_bag, tmp_path, capsys):
    out = tmp_path / 'probe.csv'
    assert cm_sim(['bag', 'export', str(small_bag), '--topic', TOPIC, '-o', str(out)]) == 0
    assert 'wrote 7 rows' in capsys.readouterr().err
    rows = list(csv.DictReader(out.open(newline='')))
    assert len(rows) == 7
    header = list(rows[0])
    assert header[:5] == ['log_time_s', 'header.stamp.sec', 'header.stamp.nanosec',
                          'header.frame_id', 'linear_acceleration.x']
    for i, row in enumerate(rows):
        want = _message(i, 0.1 * i, -0.2 * i)
        assert float(row['linear_acceleration.x']) == want['linear_acceleration']['x']
        assert float(row['linear_acceleration.y']) == want['linear_acceleration']['y']
        assert float(row['angular_velocity.x']) == want['angular_velocity']['x']
        assert [float(row[f'position.{k}']) for k in range(4)] == want['position']
        assert int(row['header.stamp.nanosec']) == want['header']['stamp']['nanosec']
        assert row['label'] == f'sample {i}' and row['header.frame_id'] == 'probe_link'
        # the variable array: as many columns as the longest, empty where a row has fewer
        assert [row[f'extra.{k}'] for k in range(2)] == \
            ['0.5' if k < i % 3 else '' for k in range(2)]


def test_export_parquet_reads_back_with_pyarrow(small_bag, tmp_path):
    pq = pytest.importorskip('pyarrow.parquet')
    for out, extra in ((tmp_path / 'probe.parquet', []),
                       (tmp_path / 'probe.data', ['--format', 'parquet'])):
        assert cm_sim(['bag', 'export', str(small_bag), '--topic', TOPIC, '-o', str(out),
                       *extra]) == 0
        table = pq.read_table(out).to_pydict()
        assert table['log_time_ns'][0] >= T0_NS + 3_000_000   # exact int64 ns
        for i in range(7):
            want = _message(i, 0.1 * i, -0.2 * i)
            assert table['linear_acceleration.x'][i] == want['linear_acceleration']['x']
            assert table['linear_acceleration.z'][i] == 9.81
            assert [table[f'position.{k}'][i] for k in range(4)] == want['position']
            assert table['label'][i] == f'sample {i}'
            assert table['extra.1'][i] == (0.5 if i % 3 == 2 else None)


def test_export_never_writes_onto_its_input(small_bag, tmp_path, capsys):
    before = small_bag.read_bytes()
    for args in (['-o', str(small_bag)], ['--csv', str(small_bag)],
                 ['-o', str(small_bag), '--format', 'parquet']):
        assert cm_sim(['bag', 'export', str(small_bag), '--topic', TOPIC, *args]) == 2
        err = capsys.readouterr().err
        assert 'is the input' in err and err.count('\n') == 1
    assert small_bag.read_bytes() == before
    assert cm_sim(['bag', 'export', str(small_bag), '--topic', TOPIC, '-o', '-',
                   '--format', 'parquet']) == 2
    assert 'Parquet is binary' in capsys.readouterr().err


def test_export_of_a_broken_schema_is_one_line_and_leaves_no_file(tmp_path, capsys):
    path = tmp_path / 'bad_schema.mcap'
    with open(path, 'wb') as f:
        writer = Ros2Writer(f)
        good = writer.register_msgdef('acme_probe/msg/Good', 'float64 x\n')
        writer.write_message('/good', good, {'x': 1.0}, log_time=1, publish_time=1)
        writer.finish()
    # the same bag with the schema text made unparsable (same length: offsets hold)
    data = path.read_bytes().replace(b'float64 x\n', b'float64 ?\n')
    path.write_bytes(data)
    out = tmp_path / 'good.csv'
    assert cm_sim(['bag', 'export', str(path), '--topic', '/good', '-o', str(out)]) == 2
    err = capsys.readouterr().err
    assert 'schema of acme_probe/msg/Good' in err and err.count('\n') == 1
    assert not out.exists()


def test_analyze_chosen_fields_finds_the_modes(modal_bag, capsys):
    assert cm_sim(['analyze', str(modal_bag), '--topic', TOPIC, '--fields',
                   'linear_acceleration.x,linear_acceleration.y', '--summary']) == 0
    captured = capsys.readouterr()
    assert 'timed by header.stamp' in captured.err
    assert 'at 1000 Hz' in captured.out and 'method ssi' in captured.out
    freqs = [float(line.split()[1]) for line in captured.out.splitlines()
             if line.strip()[:1].isdigit()]
    for f in MODES_HZ:
        assert min(abs(x - f) for x in freqs) / f < 0.01, (f, freqs)


def test_analyze_field_errors_are_one_line(small_bag, capsys):
    for fields, text in (('linear_acceleration.w', "no field 'linear_acceleration.w'"),
                         ('label', "field 'label' of message 0 is str, not a number"),
                         ('position.9', 'index 9 beyond the 4 elements')):
        assert cm_sim(['analyze', str(small_bag), '--topic', TOPIC, '--fields', fields]) == 2
        err = capsys.readouterr().err
        assert text in err and err.count('\n') == 1, err
    assert cm_sim(['analyze', str(small_bag), '--fields', 'position.0']) == 2
    assert '--fields needs --topic' in capsys.readouterr().err
    assert cm_sim(['analyze', str(small_bag), '--topic', TOPIC]) == 2
    err = capsys.readouterr().err
    assert f'{TOPIC} is {TYPE}: name its numeric fields with --fields' in err
    assert err.count('\n') == 1


IDL_SCHEMA = '''================================================================================
IDL: acme_probe/msg/Pair
module acme_probe {
  module msg {
    struct Pair {
      double x;
      sequence<float> values;
      string label;
    };
  };
};
'''


def _pair_cdr(x, values, label):
    """Little-endian CDR of acme_probe/msg/Pair, laid out by hand (independent of any
    library): each field aligned to its size, counted from after the 4-byte header."""
    import struct
    body = struct.pack('<d', x) + struct.pack('<I', len(values)) + \
        struct.pack(f'<{len(values)}f', *values)
    body += b'\0' * (-len(body) % 4)
    text = label.encode() + b'\0'
    return b'\x00\x01\x00\x00' + body + struct.pack('<I', len(text)) + text


def _idl_bag(path, payloads):
    from mcap.writer import Writer
    with open(path, 'wb') as f:
        writer = Writer(f)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema('acme_probe/msg/Pair', 'ros2idl', IDL_SCHEMA.encode())
        channel = writer.register_channel('/pair', 'cdr', schema)
        for i, data in enumerate(payloads):
            writer.add_message(channel, log_time=10 + i, publish_time=10 + i, sequence=i,
                               data=data)
        writer.finish()
    return path


def test_export_decodes_a_ros2idl_schema(tmp_path, capsys):
    path = _idl_bag(tmp_path / 'idl.mcap',
                    [_pair_cdr(0.5 + i, [1.5] * (i + 1), f'p{i}') for i in range(3)])
    out = tmp_path / 'pair.csv'
    assert cm_sim(['bag', 'export', str(path), '--topic', '/pair', '-o', str(out)]) == 0
    rows = list(csv.DictReader(out.open(newline='')))
    assert [float(r['x']) for r in rows] == [0.5, 1.5, 2.5]
    assert [r['label'] for r in rows] == ['p0', 'p1', 'p2']
    assert [r['values.2'] for r in rows] == ['', '', '1.5']
    # a message cut short, or with bytes its schema does not account for: one line, no file
    for name, data in (('short', _pair_cdr(1.0, [1.5], 'p')[:10]),
                       ('long', _pair_cdr(1.0, [1.5], 'p') + b'\0' * 16)):
        bad = _idl_bag(tmp_path / f'{name}.mcap', [data])
        capsys.readouterr()
        assert cm_sim(['bag', 'export', str(bad), '--topic', '/pair',
                       '-o', str(tmp_path / f'{name}.csv')]) == 2
        err = capsys.readouterr().err
        assert 'acme_probe/msg/Pair message' in err and err.count('\n') == 1, err
        assert not (tmp_path / f'{name}.csv').exists()


def _event_cdr(event_type, seq, request=None, response=None):
    """CDR of acme_probe/srv/AddThree_Event by hand: ServiceEventInfo (uint8, Time,
    char[16], int64), then the request and response sequences of at most one; each value
    aligned to its size from the end of the 4-byte header."""
    import struct
    body = bytearray(struct.pack('<B3xiI16s4xq', event_type, 1_700_000_000, 5, b'g' * 16, seq))
    for part in (request, response):
        body += struct.pack('<I', 0 if part is None else 1)
        for value in part or ():
            body += b'\0' * (-len(body) % 8)
            body += struct.pack('<q', value)
    return b'\x00\x01\x00\x00' + bytes(body)


def test_export_decodes_a_service_event_recorded_with_its_srv_text(tmp_path):
    """rosbag2 records /<service>/_service_event with the .srv text as the schema; the
    event's ServiceEventInfo is a standard type the bag does not define."""
    from mcap.writer import Writer
    path = tmp_path / 'service.mcap'
    with open(path, 'wb') as f:
        writer = Writer(f)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema('acme_probe/srv/AddThree_Event', 'ros2msg',
                                        b'int64 a\nint64 b\nint64 c\n---\nint64 sum\n')
        channel = writer.register_channel('/add/_service_event', 'cdr', schema)
        writer.add_message(channel, log_time=1, publish_time=1,
                           data=_event_cdr(1, 7, request=(1, 2, 3)))
        writer.add_message(channel, log_time=2, publish_time=2,
                           data=_event_cdr(2, 7, response=(6,)))
        writer.finish()
    out = tmp_path / 'events.csv'
    assert cm_sim(['bag', 'export', str(path), '--topic', '/add/_service_event',
                   '-o', str(out)]) == 0
    rows = list(csv.DictReader(out.open(newline='')))
    assert [r['info.event_type'] for r in rows] == ['1', '2']
    assert [r['info.sequence_number'] for r in rows] == ['7', '7']
    assert rows[0]['info.stamp.nanosec'] == '5'
    assert [rows[0][f'request.0.{k}'] for k in 'abc'] == ['1', '2', '3']
    assert rows[1]['response.0.sum'] == '6' and rows[1]['request.0.a'] == ''


def test_an_imu_bag_of_our_writer_exports_and_analyses_by_the_same_route(tmp_path, capsys):
    """sensor_msgs/Imu written by the project's BagWriter (rclpy's serializer, the
    schema text from the ament index) goes through the same schema decoder."""
    pq = pytest.importorskip('pyarrow.parquet')
    from sensor_msgs.msg import Imu

    from cm_base.messages import seconds_to_time
    from recording.writer import BagWriter
    _, y, _ = simulate(MODES_HZ, 30.0, RATE_HZ, gamma_per_s=1.5, n_out=2, noise_rel=0.02,
                       seed=8)
    path = tmp_path / 'imu.mcap'
    w = BagWriter(str(path))
    w.add_topic('/imu', 'sensor_msgs/msg/Imu')
    for i, (ax, ay) in enumerate(y):
        msg = Imu()
        msg.header.stamp = seconds_to_time(1_760_000_000 + i / RATE_HZ)
        msg.linear_acceleration.x, msg.linear_acceleration.y = float(ax), float(ay)
        msg.orientation_covariance[8] = -1.0
        w.write_message('/imu', msg, log_time_ns=T0_NS + i * 1_000_000)
    w.close()
    out = tmp_path / 'imu.pq'
    assert cm_sim(['bag', 'export', str(path), '--topic', '/imu', '-o', str(out)]) == 0
    table = pq.read_table(out)
    assert table.num_rows == len(y)
    np.testing.assert_array_equal(table['linear_acceleration.y'].to_numpy(), y[:, 1])
    assert set(table['orientation_covariance.8'].to_pylist()) == {-1.0}
    capsys.readouterr()
    assert cm_sim(['analyze', str(path), '--topic', '/imu', '--fields',
                   'linear_acceleration.x,linear_acceleration.y', '--summary']) == 0
    freqs = [float(line.split()[1]) for line in capsys.readouterr().out.splitlines()
             if line.strip()[:1].isdigit()]
    for f in MODES_HZ:
        assert min(abs(x - f) for x in freqs) / f < 0.01, (f, freqs)
