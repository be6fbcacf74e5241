"""No file destroys data or exhausts memory (issue 28): commands never write onto their
inputs, chunks are decompressed within a cap whatever they claim, unreadable paths are
named for what they are. Every command runs as a real ``cm_sim`` child process."""
import os
import shutil
import struct
import subprocess
import sys
import tempfile

import lz4.frame
import numpy as np
import pytest
import zstandard

from conftest import executable
from recording.bag import DEFAULT_MAX_CHUNK_MB, BagReader, BagWriter

BOMB_BYTES = 1 << 30        # what the bomb chunk expands to: twice the memory bound
BOUND_MB = 512              # README: every bag command's peak memory with the default cap
TOPIC = '/gearbox/vibration'
SAMPLE = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'bags',
                      'sample_gearbox_crack.mcap')
OP_CHUNK, OP_MESSAGE = 0x06, 0x05


# A small intermediate process starts the command and reads its peak RSS from
# RUSAGE_CHILDREN: a child forked straight from pytest would count pytest's own pages,
# which it holds between fork and exec, as its peak.
_MEASURE = """
import resource, subprocess, sys
rc = subprocess.run(sys.argv[3:], timeout=float(sys.argv[2])).returncode
with open(sys.argv[1], 'w') as f:
    f.write(str(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))
sys.exit(rc)
"""


def run_measured(args, timeout_s=120.0, env=None):
    """Run ``args`` as a fresh process; (exit code, stdout, stderr, its peak RSS in MB)."""
    with tempfile.TemporaryDirectory() as tmp:
        peak = os.path.join(tmp, 'peak_kib')
        r = subprocess.run([sys.executable, '-c', _MEASURE, peak, str(timeout_s)] + args,
                           capture_output=True, text=True, env=env, timeout=timeout_s + 30)
        with open(peak) as f:
            return r.returncode, r.stdout, r.stderr, int(f.read()) / 1024.0


def cm_sim(*args, env=None):
    return run_measured([executable('cm_sim')] + [str(a) for a in args], env=env)


def one_line_error(rc, err, *words):
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, (rc, err)
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


# ----------------------------------------------------------------------------- bombs

def _record(opcode, body):
    return struct.pack('<BQ', opcode, len(body)) + body


def _good_bag(path, values=40000, seed=1):
    from std_msgs.msg import Float64MultiArray
    w = BagWriter(path, compression='zstd')
    data = np.random.default_rng(seed).standard_normal(values)   # incompressible
    w.write_message(TOPIC, Float64MultiArray(data=data.tolist()), log_time_ns=10 ** 18)
    w.close()


def _first_chunk(blob):
    """(offset, record length, compressed payload, start and end log times)."""
    pos = 8
    while True:
        opcode, length = struct.unpack_from('<BQ', blob, pos)
        if opcode == OP_CHUNK:
            break
        pos += 9 + length
    start, end, _, _ = struct.unpack_from('<QQQI', blob, pos + 9)
    at = pos + 9 + 28
    (name_len,) = struct.unpack_from('<I', blob, at)
    at += 4 + name_len
    (n,) = struct.unpack_from('<Q', blob, at)
    return pos, length, blob[at + 8:at + 8 + n], start, end


def _bomb_records(good_raw):
    """The good chunk's schema and channel records, one short message, then one private
    record (opcode 0x80) of BOMB_BYTES zeros."""
    out, at = bytearray(), 0
    while at < len(good_raw):
        opcode, length = struct.unpack_from('<BQ', good_raw, at)
        body = good_raw[at + 9:at + 9 + length]
        if opcode == OP_MESSAGE:
            body = body[:22] + b'\0' * 8    # channel, sequence, times; a tiny payload
        out += _record(opcode, body)
        at += 9 + length
    return bytes(out) + struct.pack('<BQ', 0x80, BOMB_BYTES)


def _compress(codec, head):
    total = len(head) + BOMB_BYTES
    zeros = b'\0' * (1 << 20)
    if codec == 'zstd':
        c = zstandard.ZstdCompressor(level=1).compressobj(size=total)   # frame says its size
        out = bytearray(c.compress(head))
        for _ in range(BOMB_BYTES >> 20):
            out += c.compress(zeros)
        return bytes(out + c.flush()), total
    c = lz4.frame.LZ4FrameCompressor()
    out = bytearray(c.begin()) + c.compress(head)
    for _ in range(BOMB_BYTES >> 20):
        out += c.compress(zeros)
    return bytes(out + c.flush()), total


def _chunk(codec, payload, usize, start, end):
    name = codec.encode()
    return _record(OP_CHUNK, struct.pack('<QQQI', start, end, usize, 0) +
                   struct.pack('<I', len(name)) + name + struct.pack('<Q', len(payload)) +
                   payload)


def make_bomb(folder, layout, codec='zstd'):
    """A small MCAP whose one chunk honestly claims to expand to > 1 GiB.

    layout 'unfinished': header + the complete bomb chunk, no footer (linear scan);
    'cut': the same cut inside the chunk (the salvage path); 'indexed': a finished,
    indexed file whose chunk was swapped for the bomb, same length (read by index).
    """
    good = os.path.join(folder, 'good.mcap')
    _good_bag(good)
    with open(good, 'rb') as f:
        blob = f.read()
    pos, length, payload, start, end = _first_chunk(blob)
    bomb, total = _compress(codec, _bomb_records(zstandard.decompress(payload)))
    if layout == 'indexed':
        assert codec == 'zstd' and len(payload) - len(bomb) >= 8
        skip = len(payload) - len(bomb) - 8   # a skippable zstd frame keeps the length
        bomb += struct.pack('<II', 0x184D2A50, skip) + b'\0' * skip
        data = blob[:pos] + _chunk(codec, bomb, total, start, end) + blob[pos + 9 + length:]
    else:
        data = blob[:pos] + _chunk(codec, bomb, total, start, end)
        if layout == 'cut':
            data = data[:len(data) - len(bomb) // 2]
    path = os.path.join(folder, f'bomb_{layout}_{codec}.mcap')
    with open(path, 'wb') as f:
        f.write(data)
    return path


@pytest.fixture(scope='module')
def bombs():
    folder = tempfile.mkdtemp(prefix='cm_bomb_')
    made = {key: make_bomb(folder, *key) for key in
            [('unfinished', 'zstd'), ('cut', 'zstd'), ('indexed', 'zstd'),
             ('unfinished', 'lz4')]}
    yield made
    shutil.rmtree(folder, ignore_errors=True)


def test_the_bombs_are_what_they_claim(bombs):
    for path in bombs.values():
        assert os.path.getsize(path) < 8 * 1024 * 1024
    with open(bombs[('indexed', 'zstd')], 'rb') as f:
        blob = f.read()
    _, _, payload, _, _ = _first_chunk(blob)
    reader = zstandard.ZstdDecompressor().stream_reader(payload, read_across_frames=True)
    expanded = 0
    while expanded <= BOUND_MB << 20:   # expands past the bound (read in pieces here too)
        piece = len(reader.read(1 << 24))
        assert piece
        expanded += piece


@pytest.mark.parametrize('layout, codec, command', [
    ('unfinished', 'zstd', 'info'), ('unfinished', 'zstd', 'export'),
    ('unfinished', 'zstd', 'recover'), ('unfinished', 'zstd', 'analyze'),
    ('cut', 'zstd', 'info'), ('cut', 'zstd', 'recover'),
    ('indexed', 'zstd', 'export'), ('indexed', 'zstd', 'analyze'),
    ('unfinished', 'lz4', 'export')])
def test_a_decompression_bomb_is_refused_within_the_memory_bound(bombs, tmp_path, layout,
                                                                 codec, command):
    path = bombs[(layout, codec)]
    args = {'info': ['bag', 'info', path],
            'export': ['bag', 'export', path, '--topic', TOPIC, '--csv', tmp_path / 'x.csv'],
            'recover': ['bag', 'recover', path, '-o', tmp_path / 'r.mcap'],
            'analyze': ['analyze', path]}[command]
    rc, _, err, peak_mb = cm_sim(*args)
    line = one_line_error(rc, err, 'per-chunk cap', f'{DEFAULT_MAX_CHUNK_MB:g} MiB',
                          'CM_SIM_BAG_MAX_CHUNK_MB')
    assert 'at byte ' in line
    assert peak_mb < BOUND_MB, (peak_mb, line)
    assert not os.path.exists(tmp_path / 'r.mcap')


def test_an_indexed_bomb_still_has_its_info_from_the_summary(bombs):
    rc, out, err, peak_mb = cm_sim('bag', 'info', bombs[('indexed', 'zstd')])
    assert rc == 0, err
    assert f'Topic: {TOPIC}' in out and peak_mb < BOUND_MB


def test_the_cap_is_an_option_and_an_environment_variable(tmp_path):
    bag = tmp_path / 'big.mcap'
    _good_bag(str(bag), values=100000)   # one ~0.8 MB chunk
    out = tmp_path / 'x.csv'
    rc, _, err, _ = cm_sim('bag', 'export', bag, '--topic', TOPIC, '--csv', out,
                           '--max-chunk-mb', '0.25')
    one_line_error(rc, err, 'per-chunk cap of 0.25 MiB')
    env = dict(os.environ, CM_SIM_BAG_MAX_CHUNK_MB='0.25')
    rc, _, err, _ = cm_sim('analyze', bag, env=env)
    one_line_error(rc, err, 'per-chunk cap of 0.25 MiB')
    env['CM_SIM_BAG_MAX_CHUNK_MB'] = 'lots'
    rc, _, err, _ = cm_sim('bag', 'info', bag, env=env)
    one_line_error(rc, err, 'CM_SIM_BAG_MAX_CHUNK_MB', 'positive number')
    rc, _, err, _ = cm_sim('bag', 'export', bag, '--topic', TOPIC, '--csv', out,
                           '--max-chunk-mb', '2')
    assert rc == 0, err
    with BagReader(str(bag), max_chunk_mb=2) as r:
        assert [m.topic for m in r.messages()] == [TOPIC]


# ----------------------------------------------------------------------------- outputs

@pytest.fixture
def bag_links(tmp_path):
    """An unfinished copy of the sample bag (recover would write), a symlink and a hard
    link to it; returns (bag, symlink, hard link, the bag's bytes)."""
    bag = tmp_path / 'B.mcap'
    with open(SAMPLE, 'rb') as f:
        data = f.read()
    data = data[:len(data) - 1000]   # the writer was "killed": recover has work to do
    bag.write_bytes(data)
    (tmp_path / 'L.mcap').symlink_to('B.mcap')
    os.link(bag, tmp_path / 'H.mcap')
    return bag, tmp_path / 'L.mcap', tmp_path / 'H.mcap', data


def _outputs(bag, link, hard):
    """(input, output) pairs naming one file: the same path, another spelling of it, a
    symlink and a hard link, each way round."""
    return [(bag, bag), (bag, os.path.join(os.path.dirname(bag), '.', 'B.mcap')),
            (bag, link), (link, bag), (bag, hard)]


def test_export_never_writes_onto_its_input(bag_links):
    bag, link, hard, data = bag_links
    for inp, out in _outputs(bag, link, hard):
        rc, _, err, _ = cm_sim('bag', 'export', inp, '--topic', TOPIC, '--csv', out)
        one_line_error(rc, err, f'output {out} is the input', 'nothing written')
        assert bag.read_bytes() == data


def test_recover_never_writes_onto_its_input(bag_links):
    bag, link, hard, data = bag_links
    for inp, out in _outputs(bag, link, hard)[2:]:
        rc, _, err, _ = cm_sim('bag', 'recover', inp, '-o', out)
        one_line_error(rc, err, f'output {out} is the input')
        assert bag.read_bytes() == data
    rc, out, err, _ = cm_sim('bag', 'recover', link)   # a real copy still works
    assert rc == 0 and 'recovered' in out, err
    assert bag.read_bytes() == data


def test_a_bag_folder_file_is_an_input_too(tmp_path):
    folder = tmp_path / 'bagdir'
    folder.mkdir()
    shutil.copyfile(SAMPLE, folder / 'bagdir_0.mcap')
    before = (folder / 'bagdir_0.mcap').read_bytes()
    rc, _, err, _ = cm_sim('bag', 'export', folder, '--topic', TOPIC, '--csv',
                           folder / 'bagdir_0.mcap')
    one_line_error(rc, err, 'is the input')
    assert (folder / 'bagdir_0.mcap').read_bytes() == before


def test_report_and_fleet_analyze_never_write_onto_their_inputs(bag_links):
    bag, link, hard, data = bag_links
    for args in (['report', link, '--output', bag],
                 ['fleet-analyze', bag, '--workers', '0', '--json', hard],
                 ['fleet-analyze', bag, '--workers', '0', '--image', link]):
        rc, _, err, _ = cm_sim(*args)
        one_line_error(rc, err, 'is the input')
        assert bag.read_bytes() == data


def test_run_refuses_a_summary_onto_its_scenario_before_running(tmp_path):
    from condition_monitoring_sim.scenario import scenario_path
    scenario = tmp_path / 'healthy.yaml'
    shutil.copyfile(scenario_path('healthy'), scenario)
    before = scenario.read_bytes()
    os.link(scenario, tmp_path / 'same.json')
    rc, _, err, _ = cm_sim('run', scenario, '--json', tmp_path / 'same.json')
    one_line_error(rc, err, 'is the input')
    assert scenario.read_bytes() == before


# ----------------------------------------------------------------------------- paths

def test_a_symlink_loop_is_named_as_one(tmp_path):
    (tmp_path / 'a.mcap').symlink_to('b.mcap')
    (tmp_path / 'b.mcap').symlink_to('a.mcap')
    (tmp_path / 'gone.mcap').symlink_to('nowhere.mcap')
    loop = tmp_path / 'a.mcap'
    for args in (['bag', 'info', loop], ['report', loop], ['fleet-analyze', loop]):
        rc, _, err, _ = cm_sim(*args)
        line = one_line_error(rc, err, 'symlink loop')
        assert 'no such file' not in line
    rc, _, err, _ = cm_sim('bag', 'info', tmp_path / 'gone.mcap')
    one_line_error(rc, err, 'symlink to nowhere.mcap, which does not exist')
    rc, _, err, _ = cm_sim('bag', 'export', SAMPLE, '--topic', TOPIC, '--csv', loop)
    one_line_error(rc, err, 'output', 'symlink loop')
