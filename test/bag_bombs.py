"""Decompression bombs made on the spot, and a child's peak memory: for
test_recording_integrity.py and benchmarks/bench_bag_bombs.py."""
import os
import struct
import subprocess
import sys
import tempfile

import lz4.frame
import numpy as np
import zstandard

from recording.writer import BagWriter

BOMB_BYTES = 1 << 30        # what a bomb chunk expands to: twice the memory bound
TOPIC = '/gearbox/vibration'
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


def _record(opcode, body):
    return struct.pack('<BQ', opcode, len(body)) + body


def good_bag(path, values=40000, seed=1):
    from std_msgs.msg import Float64MultiArray
    w = BagWriter(path, compression='zstd')
    data = np.random.default_rng(seed).standard_normal(values)   # incompressible
    w.write_message(TOPIC, Float64MultiArray(data=data.tolist()), log_time_ns=10 ** 18)
    w.close()


def first_chunk(blob):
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
    good_bag(good)
    with open(good, 'rb') as f:
        blob = f.read()
    pos, length, payload, start, end = first_chunk(blob)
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
