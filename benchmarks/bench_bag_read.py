"""Reading and recovering a bag, against the mcap library reading the same file in the
same process (ratios printed; no timing target lives in the tests).

The bag is ten gearbox vibration topics, 100 blocks/s each of 100 samples x 6
channels float64 (~4.9 kB), for ``--seconds`` of recording, written with the
project's BagWriter (zstd chunks of 1 MiB), once finished and once cut at 70 %
as a SIGKILL leaves it. Timed: the mcap SeekingReader (log-time order) on the
finished file; our BagReader on it (indexed read); our BagReader on the cut
file (linear scan); ``recover`` of the cut file (scan + rewrite).

  .venv/bin/python benchmarks/bench_bag_read.py [--seconds 10]
"""
import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

TOPICS = [f'/gb{i}/gearbox/vibration' for i in range(10)]
COLUMNS = ['time', 'input_torque', 'sun', 'planet_1', 'planet_2', 'carrier']


def make_bag(path, seconds):
    from rclpy.serialization import serialize_message

    from cm_base.messages import table_to_msg
    from recording.writer import BagWriter
    rng = np.random.default_rng(1)
    blocks = [serialize_message(table_to_msg(rng.standard_normal((100, len(COLUMNS))), COLUMNS))
              for _ in range(64)]
    w = BagWriter(path)
    for t in TOPICS:
        w.add_topic(t, 'std_msgs/msg/Float64MultiArray')
    t0 = 1_760_000_000 * 10 ** 9
    n = int(seconds * 100)
    for k in range(n):
        for j, t in enumerate(TOPICS):
            w.write(t, blocks[(k + j) % len(blocks)], t0 + k * 10 ** 7 + j * 1000)
    w.close()
    return n * len(TOPICS)


def timed(fn):
    t = time.perf_counter()
    n = fn()
    return n, time.perf_counter() - t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=10.0, help='recorded seconds (default 10)')
    args = ap.parse_args(argv)
    if args.seconds <= 0:
        ap.error('--seconds must be > 0')
    from mcap.reader import SeekingReader

    from recording.reader import BagReader
    from recording.recovery import recover
    with tempfile.TemporaryDirectory() as tmp:
        full = os.path.join(tmp, 'full.mcap')
        total = make_bag(full, args.seconds)
        data = open(full, 'rb').read()
        cut = os.path.join(tmp, 'cut.mcap')
        with open(cut, 'wb') as f:
            f.write(data[:int(0.7 * len(data))])

        def lib():
            with open(full, 'rb') as f:
                return sum(1 for _ in SeekingReader(f).iter_messages(log_time_order=True))

        def ours(path):
            def run():
                with BagReader(path) as r:
                    return sum(1 for _ in r.messages())
            return run

        def rec():
            out, results = recover(cut)
            os.remove(out)
            return results[0].messages

        base_n, base_s = timed(lib)
        print(f'bag: {total} messages, {len(data) / 1e6:.1f} MB')
        print(f'mcap SeekingReader, finished file: {base_n} messages in {base_s:.3f} s '
              f'(baseline 1.00)')
        for label, fn in (('BagReader, finished file (indexed)', ours(full)),
                          ('BagReader, cut file (scan)', ours(cut)),
                          ('recover, cut file (scan + write)', rec)):
            n, s = timed(fn)
            print(f'{label}: {n} messages in {s:.3f} s, time x{s / base_s:.2f}, '
                  f'per message x{(s / n) / (base_s / base_n):.2f}')


if __name__ == '__main__':
    sys.exit(main())
