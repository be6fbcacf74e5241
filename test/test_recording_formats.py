"""The reader on every valid MCAP layout (the conformance options, written with the mcap
library's writer, the library's StreamReader as oracle), non-ROS encodings refused with
one line, and `recover`: a finished, indexed copy of an unfinished bag that other readers
(rosbags, the mcap library with CRC checks) open."""
import hashlib
import os
import struct
from pathlib import Path

import pytest
import yaml
from mcap.reader import SeekingReader
from mcap.stream_reader import StreamReader
from rclpy.serialization import serialize_message
from recording_support import (SILENT_TOPIC, mcap_variants, oracle_messages, variant_messages,
                               variant_name, write_variant)
from std_msgs.msg import Float64MultiArray

from condition_monitoring_sim.cli import main as cm_sim
from recording.errors import BagError, UnsupportedEncodingError
from recording.reader import BagReader
from recording.recovery import recover
from recording.split_writer import SplitBagWriter
from recording.writer import BagWriter

VARIANTS = mcap_variants()
FULL = {**dict.fromkeys(VARIANTS[0], True), 'padding': False}   # what our writer does
COMPRESSIONS = ('zstd', 'lz4', 'none')


def _ours(path):
    with BagReader(path) as r:
        return [(m.topic, m.type, m.log_time_ns, m.publish_time_ns, m.sequence, m.data)
                for m in r.messages()]


def _check_info(path, want, topics):
    with BagReader(path) as r:
        info = r.info()
    assert info.message_count == len(want)
    assert info.start_ns == min(m[2] for m in want) and info.end_ns == max(m[2] for m in want)
    counts = {t: 0 for t in topics}
    for m in want:
        counts[m[0]] += 1
    assert {t.name: (t.type, t.count, t.serialization_format) for t in info.topics} == \
        {t: (ty, counts[t], enc) for t, (ty, enc) in topics.items()}
    assert info.recoveries == []


def test_generator_covers_every_option_combination():
    assert len(VARIANTS) == 128 + 32   # chunked: 2^7; unchunked: no index options, 2^5
    assert len({variant_name(v) for v in VARIANTS}) == len(VARIANTS)
    for option in ('padding', 'repeat_channels', 'repeat_schemas', 'statistics',
                   'summary_offsets', 'chunk_index', 'message_index'):
        assert any(v[option] for v in VARIANTS) and any(not v[option] for v in VARIANTS)


def test_generated_variants_really_differ(tmp_path):
    """The options reach the file: checked with the mcap library's own summary reader."""
    msgs = variant_messages(20)
    base = FULL
    full = write_variant(tmp_path / 'full.mcap', base, msgs)
    s = SeekingReader(open(full, 'rb')).get_summary()
    assert s.statistics and s.channels and s.schemas and len(s.chunk_indexes) > 1
    assert all(ci.message_index_offsets for ci in s.chunk_indexes)
    bare = write_variant(tmp_path / 'bare.mcap', {**base, 'repeat_channels': False,
                                                  'repeat_schemas': False,
                                                  'message_index': False}, msgs)
    s = SeekingReader(open(bare, 'rb')).get_summary()
    assert not s.channels and not s.schemas and s.statistics.channel_count == 5
    assert not any(ci.message_index_offsets for ci in s.chunk_indexes)
    padded = write_variant(tmp_path / 'pad.mcap', {**base, 'padding': True}, msgs)
    assert os.path.getsize(padded) > os.path.getsize(full)


@pytest.mark.parametrize('shuffled', [False, True], ids=['in_order', 'shuffled_times'])
@pytest.mark.parametrize('variant', VARIANTS, ids=variant_name)
def test_reader_matches_stream_reader_on_every_variant(tmp_path, variant, shuffled):
    i = VARIANTS.index(variant)
    msgs = variant_messages(40, shuffled=shuffled, seed=i)
    path = write_variant(tmp_path / 'v.mcap', variant, msgs,
                         compression=COMPRESSIONS[i % 3] if variant['chunked'] else 'none')
    want, topics = oracle_messages(path)
    assert len(want) == len(msgs) and SILENT_TOPIC[0] in topics
    # log-time order; equal times keep file order (a stable sort of the oracle's order)
    assert _ours(path) == sorted(want, key=lambda m: m[2])
    _check_info(path, want, topics)
    with BagReader(path) as r:
        only = [(m.topic, m.log_time_ns) for m in r.messages(['/v/chatter', '/v/joints'])]
        indexed = r._files[0].indexed
    assert only == [(m[0], m[2]) for m in sorted(want, key=lambda m: m[2])
                    if m[0] in ('/v/chatter', '/v/joints')]
    # the summary is used exactly when it describes the whole file
    whole = variant['chunked'] and variant['chunk_index'] and variant['statistics'] and \
        variant['repeat_channels'] and variant['repeat_schemas']
    assert indexed == whole


def test_wrong_chunk_index_falls_back_to_a_scan(tmp_path):
    path = write_variant(tmp_path / 'v.mcap', FULL, variant_messages(30))
    want, topics = oracle_messages(path)
    with open(path, 'rb') as f:
        s = SeekingReader(f).get_summary()
    data = bytearray(path.read_bytes())
    # move the second chunk index's offset 3 bytes: it no longer points at a chunk
    offset = s.chunk_indexes[1].chunk_start_offset
    at = data.index(struct.pack('<Q', offset), data.index(b'\x08', offset + 9))
    data[at:at + 8] = struct.pack('<Q', offset + 3)
    bad = tmp_path / 'bad_index.mcap'
    bad.write_bytes(bytes(data))
    with open(bad, 'rb') as f:
        assert SeekingReader(f).get_summary().chunk_indexes[1].chunk_start_offset == offset + 3
    assert _ours(bad) == want
    _check_info(bad, want, topics)


@pytest.mark.parametrize('message_encoding, schema_encoding, words', [
    ('json', 'jsonschema', "message encoding 'json'"),
    ('protobuf', 'protobuf', "message encoding 'protobuf'"),
    ('cdr', 'omgidl', "schema encoding 'omgidl'"),
    ('cdr', '', "schema encoding ''"),
])
def test_non_ros_encodings_are_refused_with_one_line(tmp_path, capsys, message_encoding,
                                                     schema_encoding, words):
    v = FULL
    for i, variant in enumerate((v, {**v, 'repeat_channels': False, 'chunked': False,
                                     'chunk_index': False, 'message_index': False})):
        path = write_variant(tmp_path / f'x{i}.mcap', variant, variant_messages(5),
                             message_encoding=message_encoding, schema_encoding=schema_encoding)
        with pytest.raises(UnsupportedEncodingError) as err:
            BagReader(path)
        assert words in str(err.value) and '\n' not in str(err.value)
        for argv in (['bag', 'info', str(path)],
                     ['bag', 'export', str(path), '--topic', '/v/chatter', '--csv', '-'],
                     ['bag', 'recover', str(path)]):
            assert cm_sim(argv) == 2
            err_lines = capsys.readouterr().err.strip().splitlines()
            assert len(err_lines) == 1 and words in err_lines[0], err_lines
        assert not (tmp_path / f'x{i}.recovered.mcap').exists()


def _bag_with_chunks(path, n=60, chunk_size=4000):
    w = BagWriter(str(path), chunk_size=chunk_size)
    w.add_topic('/r/data', 'std_msgs/msg/Float64MultiArray')
    t0 = 1_760_000_000 * 10 ** 9
    for i in range(n):
        w.write('/r/data', serialize_message(Float64MultiArray(data=[float(i)] * 50)),
                t0 + i * 10 ** 7)
    return w


def _record_ends(data):
    """Byte offsets where each top-level record ends, from the mcap StreamReader."""
    import io
    f = io.BytesIO(data)
    ends = []
    for _ in StreamReader(f, emit_chunks=True).records:
        ends.append(f.tell())
    return ends


def test_recovery_message_says_nothing_lost_only_when_so(tmp_path):
    w = _bag_with_chunks(tmp_path / 'a.mcap')
    w.close()
    data = (tmp_path / 'a.mcap').read_bytes()
    ends = _record_ends(data)
    clean = tmp_path / 'clean_cut.mcap'
    clean.write_bytes(data[:ends[4]])     # killed right after a flush: ends on a record
    rec = BagReader(clean).recoveries[0]
    assert rec.lost_bytes == 0 and 'all %d bytes readable' % len(data[:ends[4]]) in str(rec)
    assert '%' not in str(rec) and 'lost' not in str(rec)
    ragged = tmp_path / 'ragged.mcap'
    ragged.write_bytes(data[:ends[4] + 7])  # 7 bytes of a record that never finished
    rec = BagReader(ragged).recoveries[0]
    assert rec.lost_bytes == 7 and 'the last 7 bytes (an incomplete record) are lost' in str(rec)
    assert '(99.9 %)' in str(rec) or '100.0 %' not in str(rec)


def _sha(path):
    return hashlib.sha256(open(path, 'rb').read()).hexdigest()


def _other_readers_agree(path, want_stamps):
    """rosbags AnyReader and the mcap library (CRCs validated) read ``path`` fully."""
    from rosbags.highlevel import AnyReader
    with open(path, 'rb') as f:
        n = sum(1 for r in StreamReader(f, validate_crcs=True).records
                if type(r).__name__ == 'Message')
    assert n == len(want_stamps)
    with open(path, 'rb') as f:
        s = SeekingReader(f, validate_crcs=True).get_summary()
        assert s.statistics.message_count == n and s.chunk_indexes
        assert [m.log_time for _, _, m in SeekingReader(f, validate_crcs=True).iter_messages(
            log_time_order=True)] == want_stamps
    with AnyReader([Path(path)]) as bag:
        got = [(c.topic, ts, bag.deserialize(raw, c.msgtype)) for c, ts, raw in bag.messages()]
    assert [ts for _, ts, _ in got] == want_stamps
    return got


@pytest.mark.parametrize('cut', ['record_boundary', 'inside_a_chunk', 'inside_the_summary'])
def test_recover_writes_a_copy_other_readers_open(tmp_path, capsys, cut):
    w = _bag_with_chunks(tmp_path / 'full.mcap')
    w.close()
    data = (tmp_path / 'full.mcap').read_bytes()
    ends = _record_ends(data)
    at = {'record_boundary': ends[6], 'inside_a_chunk': ends[6] + 100,
          'inside_the_summary': len(data) - 60}[cut]
    src = tmp_path / 'crashed.mcap'
    src.write_bytes(data[:at])
    before = _sha(src)
    with BagReader(src) as r:
        kept = [(m.topic, m.log_time_ns, m.decode()) for m in r.messages()]
        assert len(r.recoveries) == 1
    assert 0 < len(kept) <= 60
    out, results = recover(src)
    assert out == str(tmp_path / 'crashed.recovered.mcap') and _sha(src) == before
    assert results[0].messages == len(kept) and results[0].topics == {'/r/data': len(kept)}
    got = _other_readers_agree(out, [t for _, t, _ in kept])
    assert [list(m.data) for _, _, m in got] == [list(m.data) for _, _, m in kept]
    with BagReader(out) as r:
        assert r.recoveries == [] and r._files[0].indexed
        t = r.topics()[0]
        assert t.type == 'std_msgs/msg/Float64MultiArray' and t.type_hash.startswith('RIHS01_')
    with pytest.raises(BagError, match='already exists'):
        recover(src)
    assert _sha(src) == before
    # the CLI: what was recovered and what was lost, then a refusal to overwrite
    os.remove(out)
    assert cm_sim(['bag', 'recover', str(src), '-o', str(tmp_path / 'again.mcap')]) == 0
    text = capsys.readouterr().out
    assert f'recovered {src} -> {tmp_path / "again.mcap"}: {len(kept)} messages' in text
    lost = [ln for ln in text.splitlines() if ln.startswith('lost:')]
    assert len(lost) == 1
    if cut == 'record_boundary':
        assert 'bytes of' not in lost[0] and 'nothing that reached the disk' in lost[0]
    else:
        assert f'the last {at - ends[6] if cut != "inside_the_summary" else ""}' in lost[0]
    assert cm_sim(['bag', 'recover', str(src), '-o', str(tmp_path / 'again.mcap')]) == 2
    assert 'already exists' in capsys.readouterr().err
    assert _sha(src) == before


def test_recover_a_finished_file_is_a_no_op(tmp_path, capsys):
    w = _bag_with_chunks(tmp_path / 'done.mcap')
    w.close()
    out, results = recover(tmp_path / 'done.mcap')
    assert out is None and results[0].action == 'complete' and results[0].messages == 60
    assert cm_sim(['bag', 'recover', str(tmp_path / 'done.mcap')]) == 0
    assert 'nothing to recover' in capsys.readouterr().out
    assert sorted(os.listdir(tmp_path)) == ['done.mcap']
    # a finished file without the indexes other readers rely on gets an indexed copy
    v = {**dict.fromkeys(VARIANTS[0], False), 'chunked': True}
    bare = write_variant(tmp_path / 'bare.mcap', v, variant_messages(10))
    out, results = recover(bare)
    assert results[0].action == 'recovered' and results[0].recovery is None
    want, _ = oracle_messages(bare)
    _other_readers_agree(out, sorted(m[2] for m in want))
    (tmp_path / 'empty_folder').mkdir()
    for bad in (tmp_path / 'missing.mcap', tmp_path / 'empty_folder'):
        assert cm_sim(['bag', 'recover', str(bad)]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_recover_a_split_bag_folder(tmp_path, capsys):
    """A split recording killed in its third file: the metadata lists two files."""
    folder = tmp_path / 'run'
    w = SplitBagWriter(folder, split_size_bytes=6000)
    w.add_topic('/r/data', 'std_msgs/msg/Float64MultiArray')
    t0 = 1_760_000_000 * 10 ** 9
    stamps = []
    for i in range(40):
        w.write('/r/data', serialize_message(Float64MultiArray(data=[float(i)] * 50)),
                t0 + i * 10 ** 7)
        stamps.append(t0 + i * 10 ** 7)
        if len(os.listdir(folder)) >= 4:   # metadata.yaml + run_0..run_2
            break
    w.flush()   # ... and the process dies here: run_2.mcap has no summary
    names = sorted(os.listdir(folder))
    assert names == ['metadata.yaml', 'run_0.mcap', 'run_1.mcap', 'run_2.mcap']
    before = {n: _sha(folder / n) for n in names}
    out, results = recover(folder)
    assert out == str(tmp_path / 'run.recovered')
    assert {n: _sha(folder / n) for n in names} == before   # input untouched
    assert [r.action for r in results] == ['copied', 'copied', 'recovered']
    meta = yaml.safe_load(open(os.path.join(out, 'metadata.yaml')))['rosbag2_bagfile_information']
    assert meta['relative_file_paths'] == ['run_0.mcap', 'run_1.mcap', 'run_2.mcap']
    assert meta['message_count'] == len(stamps)
    assert sum(f['message_count'] for f in meta['files']) == len(stamps)
    from rosbags.highlevel import AnyReader
    with AnyReader([Path(out)]) as bag:
        assert [ts for _, ts, _ in bag.messages()] == stamps
    with BagReader(out) as r:
        assert r.recoveries == [] and [m.log_time_ns for m in r.messages()] == stamps
    assert cm_sim(['bag', 'recover', str(folder)]) == 2   # the output exists
    assert 'already exists' in capsys.readouterr().err
    w.close()


def test_unfinished_files_are_found_and_never_overwritten(tmp_path):
    from recording.recovery import unfinished_files
    w = _bag_with_chunks(tmp_path / 'done.mcap')
    w.close()
    data = (tmp_path / 'done.mcap').read_bytes()
    (tmp_path / 'killed.mcap').write_bytes(data[:len(data) // 2])
    (tmp_path / 'split').mkdir()
    (tmp_path / 'split' / 'split_0.mcap').write_bytes(data)
    (tmp_path / 'split' / 'split_1.mcap').write_bytes(data[:300])
    (tmp_path / 'notes.mcap').write_bytes(b'not an mcap file at all')
    assert unfinished_files(tmp_path) == [str(tmp_path / 'killed.mcap'), str(tmp_path / 'split')]
    assert unfinished_files(tmp_path, exclude=[tmp_path / 'split']) == [
        str(tmp_path / 'killed.mcap')]
    # a recorder must not truncate a killed recording by writing to the same path
    before = _sha(tmp_path / 'killed.mcap')
    for target, kw in ((tmp_path / 'killed.mcap', {}),
                       (tmp_path / 'split', {'split_size_bytes': 1000})):
        with pytest.raises(BagError, match='unfinished recording .* .cm_sim bag recover'):
            SplitBagWriter(target, **kw)
    assert _sha(tmp_path / 'killed.mcap') == before
    assert len((tmp_path / 'split' / 'split_1.mcap').read_bytes()) == 300
    # nor a finished one, nor any other file (issue 28: no file can destroy data)
    done = _sha(tmp_path / 'done.mcap')
    with pytest.raises(BagError, match='done.mcap is a finished recording: not overwritten'):
        SplitBagWriter(tmp_path / 'done.mcap')
    with pytest.raises(BagError, match='notes.mcap is an existing file: not overwritten'):
        SplitBagWriter(tmp_path / 'notes.mcap')
    assert _sha(tmp_path / 'done.mcap') == done
    # once recovered, a file is no longer reported
    recover(tmp_path / 'killed.mcap')
    recover(tmp_path / 'split')
    assert unfinished_files(tmp_path) == []


@pytest.mark.parametrize('compression', COMPRESSIONS)
def test_messages_before_the_cut_in_a_cut_off_chunk_are_recovered(tmp_path, compression):
    """Killed while writing a chunk: the complete messages at its start (zstd and lz4
    decode block by block) are recovered too, in order, and the copy opens elsewhere."""
    import numpy as np
    rng = np.random.default_rng(5)
    path = tmp_path / 'big.mcap'
    w = BagWriter(str(path), chunk_size=900_000, compression=compression)
    w.add_topic('/r/noise', 'std_msgs/msg/Float64MultiArray')
    t0 = 1_760_000_000 * 10 ** 9
    stamps = [t0 + i * 10 ** 6 for i in range(400)]
    for t in stamps:   # noise: a chunk compresses to several zstd/lz4 blocks
        w.write('/r/noise', serialize_message(Float64MultiArray(
            data=rng.standard_normal(1000).tolist())), t)
    w.close()
    data = path.read_bytes()
    ends = _record_ends(data)
    with open(path, 'rb') as f:
        first = SeekingReader(f).get_summary().chunk_indexes
    assert len(first) >= 2
    cut_in = first[1]   # cut 60 % into the second chunk
    at = cut_in.chunk_start_offset + int(0.6 * cut_in.chunk_length)
    assert at not in ends
    src = tmp_path / 'cut.mcap'
    src.write_bytes(data[:at])
    with open(path, 'rb') as f:
        first_chunk_msgs = sum(1 for _, _, m in SeekingReader(f).iter_messages()
                               if m.log_time <= first[0].message_end_time)
    with BagReader(src) as r:
        got = [m.log_time_ns for m in r.messages()]
        rec = r.recoveries[0]
    print(f'{compression}: {first_chunk_msgs} in complete chunks + {rec.salvaged} salvaged '
          f'of the cut chunk')
    assert got == stamps[:len(got)]
    assert len(got) > first_chunk_msgs + 50 and rec.salvaged == len(got) - first_chunk_msgs
    assert f'({rec.salvaged} of them from the start of a cut-off chunk)' in str(rec)
    out, _ = recover(src)
    _other_readers_agree(out, got)


def test_a_damaged_chunk_in_a_finished_file_is_skipped_and_reported(tmp_path, capsys):
    w = _bag_with_chunks(tmp_path / 'ok.mcap', n=80)
    w.close()
    with open(tmp_path / 'ok.mcap', 'rb') as f:
        s = SeekingReader(f).get_summary()
    every, _ = oracle_messages(tmp_path / 'ok.mcap')
    bad_ci = s.chunk_indexes[2]
    data = bytearray((tmp_path / 'ok.mcap').read_bytes())
    mid = bad_ci.chunk_start_offset + bad_ci.chunk_length - 40   # inside its zstd data
    data[mid:mid + 8] = b'\xa5' * 8
    bad = tmp_path / 'bad.mcap'
    bad.write_bytes(bytes(data))
    want = [m[2] for m in every
            if not bad_ci.message_start_time <= m[2] <= bad_ci.message_end_time]
    assert 0 < len(want) < len(every)
    with BagReader(bad) as r:
        assert r.recoveries == [] and r._files[0].indexed   # looks fine from the summary
        assert [m.log_time_ns for m in r.messages()] == want   # the scan takes over
        assert len(r.recoveries) == 1 and r.recoveries[0].damaged_chunks == 1
    assert cm_sim(['bag', 'export', str(bad), '--topic', '/r/data',
                   '--csv', str(tmp_path / 'x.csv')]) == 0
    assert '1 damaged chunks skipped' in capsys.readouterr().err
    out, results = recover(bad)
    assert results[0].action == 'recovered' and results[0].messages == len(want)
    assert '1 damaged chunks, whose messages cannot be read' in results[0].lost_text()
    assert 'flushed' not in results[0].lost_text()
    _other_readers_agree(out, want)
