"""Recorder throughput without drops, against writing the same serialised messages
directly with the ``mcap`` library in a loop (same run, ratio printed).

The load is the target case: ten gearbox simulators at 10 kHz, each publishing
about 100 blocks/s of 100 samples x 6 channels float64 (~4.9 kB), i.e.
~1000 messages/s and ~5 MB/s on ten topics. The benchmark offers that load
and higher multiples from one publisher process (ten publishers), records
with the real ``recorder`` executable over DDS (localhost only, random
domain), and counts what reached the bag. "Without drops" = every sent
message is in the file.

  .venv/bin/python benchmarks/bench_recorder.py [--seconds 5] [--levels 1000,2000,3000]
"""
import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

COLUMNS = ['time', 'input_torque', 'sun', 'planet_1', 'planet_2', 'carrier']
TOPICS = [f'/gb{i}/gearbox/vibration' for i in range(10)]


def block_message(i=0):
    from cm_base.messages import table_to_msg
    rng = np.random.default_rng(i)
    return table_to_msg(rng.standard_normal((100, len(COLUMNS))), COLUMNS)


def baseline_mcap_loop(n, path):
    """Messages/s and MB/s writing the same serialised blocks straight with mcap.Writer."""
    from mcap.writer import Writer
    from rclpy.serialization import serialize_message
    from recording.typesupport import message_definition
    data = [serialize_message(block_message(i)) for i in range(256)]
    with open(path, 'wb') as f:
        w = Writer(f)
        w.start(profile='ros2', library='bench')
        sid = w.register_schema('std_msgs/msg/Float64MultiArray', 'ros2msg',
                                message_definition('std_msgs/msg/Float64MultiArray').encode())
        cids = [w.register_channel(t, 'cdr', sid) for t in TOPICS]
        t0 = time.perf_counter()
        now = time.time_ns()
        for i in range(n):
            w.add_message(cids[i % len(cids)], now + i, data[i % len(data)], now + i)
        w.finish()
        dt = time.perf_counter() - t0
    size = len(data[0])
    return n / dt, n * size / dt / 1e6, size


def publish(rate_hz, seconds):
    """Publisher process: ten topics round-robin at ``rate_hz`` messages/s in total."""
    import rclpy
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    node = rclpy.create_node('bench_publisher')
    pubs = [node.create_publisher(Float64MultiArray, t, 100) for t in TOPICS]
    deadline = time.monotonic() + 60
    while not all(p.get_subscription_count() for p in pubs):
        if time.monotonic() > deadline:
            print('no recorder matched', flush=True)
            return 1
        time.sleep(0.05)
    time.sleep(1.0)
    msgs = [block_message(i) for i in range(256)]
    n_total = int(rate_hz * seconds)
    t0 = time.monotonic()
    for i in range(n_total):
        pubs[i % len(pubs)].publish(msgs[i % len(msgs)])
        due = t0 + (i + 1) / rate_hz
        delay = due - time.monotonic()
        if delay > 0.002:
            time.sleep(delay)
    dt = time.monotonic() - t0
    print(f'sent {n_total} {dt:.3f}', flush=True)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def run_level(rate_hz, seconds, workdir, env):
    from recording.reader import BagReader
    out = os.path.join(workdir, f'rec_{rate_hz}.mcap')
    exe = os.path.join(os.path.dirname(sys.executable), 'recorder')
    rec = subprocess.Popen([exe, '--ros-args', '-p', f'output:={out}',
                            '-p', 'topics:=[' + ','.join(TOPICS) + ']',
                            '-p', 'poll_period_s:=0.2'],
                           stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, env=env)
    try:
        pub = subprocess.run([sys.executable, __file__, '--publish', str(rate_hz),
                              '--seconds', str(seconds)], capture_output=True, text=True,
                             env=env, timeout=seconds + 120)
        line = [ln for ln in pub.stdout.splitlines() if ln.startswith('sent ')]
        if not line:
            raise RuntimeError(f'publisher failed: {pub.stdout} {pub.stderr[-500:]}')
        sent, send_s = int(line[0].split()[1]), float(line[0].split()[2])
        time.sleep(1.0)
    finally:
        rec.send_signal(signal.SIGINT)
        try:
            rec.wait(30)
        except subprocess.TimeoutExpired:
            rec.kill()
            rec.wait(5)
    with BagReader(out) as r:
        info = r.info()
    recorded = info.message_count
    mb = os.path.getsize(out) / 1e6
    return sent, send_s, recorded, mb


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=5.0)
    ap.add_argument('--levels', default="1000,2000,4000",
                    help='offered total message rates (msg/s); 1000 = ten simulators at 10 kHz')
    ap.add_argument('--publish', type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    from cm_base.rosenv import prepare_ros_environment
    prepare_ros_environment()
    if args.publish:
        return publish(args.publish, args.seconds)

    from cm_base.remote import local_dds_env
    # the project's local-only DDS set-up (a domain in 1-101: higher IDs put DDS ports in
    # the ephemeral port range)
    env = local_dds_env(dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                             RCUTILS_LOGGING_BUFFERED_STREAM='0'))
    with tempfile.TemporaryDirectory() as workdir:
        base_rate, base_mbs, size = baseline_mcap_loop(20000, os.path.join(workdir, 'base.mcap'))
        print(f'message: 100 x 6 float64 block, {size} bytes serialised')
        print(f'baseline  mcap.Writer loop: {base_rate:9.0f} msg/s {base_mbs:8.1f} MB/s')
        best = None
        for level in [float(x) for x in args.levels.split(',')]:
            sent, send_s, recorded, file_mb = run_level(level, args.seconds, workdir, env)
            drops = sent - recorded
            print(f'recorder  offered {level:6.0f} msg/s: sent {sent} in {send_s:.2f} s '
                  f'({sent / send_s:.0f} msg/s, {sent * size / send_s / 1e6:.1f} MB/s), '
                  f'recorded {recorded}, dropped {drops}, file {file_mb:.1f} MB')
            if drops == 0:
                best = (sent / send_s, sent * size / send_s / 1e6)
        if best is None:
            print('recorder dropped messages at every level')
            return 1
        print(f'recorder without drops: {best[0]:.0f} msg/s, {best[1]:.1f} MB/s '
              f'= {best[0] / base_rate:.3f} x the direct mcap loop '
              f'(target: ten 10 kHz gearbox simulators = 1000 msg/s, ~5 MB/s: '
              f'{"met" if best[0] >= 990 else "NOT met"})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
