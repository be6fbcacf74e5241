"""Reading a bag of a type that is not installed: ``bag export`` (CSV, Parquet) and the
field read of ``analyze --fields``, in messages per second (figures printed; no timing
target lives in the tests).

The bag holds ``--messages`` one-sample messages of a made-up IMU-shaped type
(a stamp, two 3-vectors, a float64[9] covariance, a string: 18 columns flattened), written by the
mcap library's ROS 2 writer, decoded here from the bag's own schema.

  .venv/bin/python benchmarks/bench_bag_export.py [--messages 20000]
"""
import argparse
import io
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

TYPE = 'bench_probe/msg/Sample'
SCHEMA = '''bench_probe/Stamp stamp
bench_probe/Vec linear_acceleration
bench_probe/Vec angular_velocity
float64[9] covariance
string frame
================================================================================
MSG: bench_probe/Stamp
int32 sec
uint32 nanosec
================================================================================
MSG: bench_probe/Vec
float64 x
float64 y
float64 z
'''


def make_bag(path, n):
    from mcap_ros2.writer import Writer
    t0 = 1_760_000_000 * 10 ** 9
    with open(path, 'wb') as f:
        w = Writer(f)
        schema = w.register_msgdef(TYPE, SCHEMA)
        for i in range(n):
            t = t0 + i * 1_000_000
            w.write_message('/probe', schema, {
                'stamp': {'sec': t // 10 ** 9, 'nanosec': t % 10 ** 9}, 'frame': 'link',
                'linear_acceleration': {'x': 0.1 * i, 'y': 0.2, 'z': 9.81},
                'angular_velocity': {'x': 0.0, 'y': 0.01 * i, 'z': 0.0},
                'covariance': [0.0] * 9}, log_time=t, publish_time=t)
        w.finish()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--messages', type=int, default=20000)
    args = ap.parse_args()
    from recording.export import export_topic
    from recording.reader import BagReader
    from recording.schemas import topic_fields
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'probe.mcap')
        make_bag(path, args.messages)
        rows = {}
        for fmt in ('csv', 'parquet'):
            out = io.StringIO() if fmt == 'csv' else open(os.path.join(tmp, 'x.parquet'), 'wb')
            with BagReader(path) as bag:
                t = time.perf_counter()
                n = export_topic(bag.messages(['/probe']), bag.schemas(), out, fmt)
                rows[fmt] = (n, time.perf_counter() - t)
            out.close()
        with BagReader(path) as bag:
            t = time.perf_counter()
            t_ns, values, _ = topic_fields(bag, '/probe', ['linear_acceleration.x',
                                                           'angular_velocity.y'])
            rows['fields'] = (len(t_ns), time.perf_counter() - t)
    print(f'{args.messages} messages of {TYPE} (not installed), 18 columns flattened')
    for name, label in (('csv', 'bag export to CSV'), ('parquet', 'bag export to Parquet'),
                        ('fields', 'analyze --fields read (2 fields)')):
        n, dt = rows[name]
        print(f'{label:<34} {dt:7.3f} s  {n / dt:9.0f} messages/s')


if __name__ == '__main__':
    main()
