"""Regenerate bags/sample_gearbox_crack.mcap: the healthy-then-cracked gearbox, recorded.

Runs the real ``gearbox_sim`` node (real_time_factor 0: as fast as it can,
on sim time, publishing /clock) and the real ``recorder`` (use_sim_time, so
log times are sim times), healthy for ``--crack-at`` sim seconds, then sets
``mesh_stiffness_factor`` to 0.8 (the seed paper's Table 2 crack) as
``ros2 param set`` would, up to ``--duration``. The simulator holds at
sim-time checkpoints (``pause_at_s``) until this script has received the
blocks up to them, so the recorder is never outrun and no block is lost;
the script checks the bag afterwards (every block, no time gaps).

  .venv/bin/python -m recording.make_sample [--output bags/sample_gearbox_crack.mcap]

DDS stays on this machine (LOCALHOST, a random ROS_DOMAIN_ID where no other
node is seen, unless ROS_DOMAIN_ID is set).
"""
import argparse
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time

import numpy as np

from cm_base.messages import msg_to_scalars, msg_to_table
from cm_base.remote import local_dds_env, set_remote_parameters
from cm_base.rosenv import prepare_ros_environment
from recording.cli import format_info
from recording.reader import BagReader

CRACK_FACTOR = 0.8   # paper Table 2: mesh stiffness x 0.8 = cracked
STEP_S = 0.2         # sim seconds released per checkpoint (< publisher depth in blocks)
TOPICS = ['/gearbox/vibration', '/gearbox/joint_states', '/gearbox/true_modes', '/clock']


def _wait(pred, timeout_s, what, procs):
    end = time.monotonic() + timeout_s
    while not pred():
        for p in procs:
            if p.poll() is not None:
                raise RuntimeError(f'{p.args[0]} exited ({p.returncode}) waiting for {what}')
        if time.monotonic() > end:
            raise RuntimeError(f'timed out waiting for {what}; ' + ' | '.join(
                f'{p.name}: {"".join(p.log)[-600:]}' for p in procs))
        time.sleep(0.01)


def quiet_domain(tries=8, listen_s=1.5, exclude=()):
    """A random ROS domain (1..101) where no other node is seen on this machine, so other
    runs (tests, demos) cannot leak into the sample; never one of ``exclude`` (domains
    the caller knows are taken even while they are quiet)."""
    import rclpy
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rng = random.SystemRandom()
    free = [d for d in range(1, 102) if d not in set(exclude)] or list(range(1, 102))
    domain = rng.choice(free)
    for _ in range(tries):
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        try:
            node = rclpy.create_node('make_sample_probe', context=context)
            time.sleep(listen_s)
            others = [n for n in node.get_node_names() if n != 'make_sample_probe']
            node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)
        if not others:
            return domain
        domain = rng.choice(free)
    return domain


def make_sample(output, duration_s=8.0, crack_at_s=4.0, sample_rate_hz=5000.0, block=100,
                seed=0, timeout_s=300.0):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64MultiArray

    from cm_base.node_utils import spin_in_thread
    if not os.environ.get('ROS_DOMAIN_ID'):
        os.environ['ROS_DOMAIN_ID'] = str(quiet_domain())
    os.environ.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')  # see progress lines live
    local_dds_env()
    prepare_ros_environment()
    bindir = os.path.dirname(sys.executable)
    out_dir = os.path.dirname(os.path.abspath(output))
    os.makedirs(out_dir, exist_ok=True)
    if os.path.exists(output):
        os.remove(output)
    logs = {'gearbox_sim': [], 'recorder': []}

    def start(name, cmd):
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        proc.name, proc.log = name, logs[name]
        threading.Thread(target=lambda: logs[name].extend(proc.stdout), daemon=True).start()
        return proc

    # gearbox_sim first, then the recorder: its first graph poll already sees the topics.
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('make_sample', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spin_in_thread(executor)
    gb = start('gearbox_sim', [
        os.path.join(bindir, 'gearbox_sim'), '--ros-args', '-p', 'real_time_factor:=0.0',
        '-p', f'sample_rate_hz:={sample_rate_hz}', '-p', f'block_size:={block}',
        '-p', f'seed:={seed}', '-p', 'pause_at_s:=0.0', '-p', 'noise_rel:=0.01'])
    procs = [gb]
    _wait(lambda: 'gearbox_sim' in node.get_node_names(), 60, 'gearbox_sim', procs)
    rec = start('recorder', [
        os.path.join(bindir, 'recorder'), '--ros-args', '-p', f'output:={output}',
        '-p', 'topics:=[' + ','.join(TOPICS) + ']', '-p', 'poll_period_s:=0.2',
        '-p', 'use_sim_time:=true'])
    procs.append(rec)
    last = {'t': None, 't0': None}

    def on_block(msg):
        table, _ = msg_to_table(msg, require=('time',))
        if last['t0'] is None:
            last['t0'] = table[0, 0]
        last['t'] = table[-1, 0] + 1.0 / sample_rate_hz
    node.create_subscription(Float64MultiArray, 'gearbox/vibration', on_block, 1000)
    block_s = block / sample_rate_hz
    try:
        _wait(lambda: all(any(f'recording {t} [' in ln for ln in logs['recorder'])
                          for t in TOPICS), 60, 'the recorder to subscribe', procs)
        _wait(lambda: node.count_subscribers('gearbox/vibration') >= 2, 30,
              'the recorder and this script to subscribe', procs)
        time.sleep(1.0)  # let both subscriptions finish matching
        points = [round(k * STEP_S, 9) for k in range(1, int(round(duration_s / STEP_S)) + 1)]
        for point in points:
            values = {'pause_at_s': math.ceil(point / block_s - 1e-9) * block_s}
            if abs(point - STEP_S - crack_at_s) < 1e-9:
                values = {'mesh_stiffness_factor': CRACK_FACTOR, **values}
            res = set_remote_parameters(node, 'gearbox_sim', values, atomic=True)
            if not res[0][0]:
                raise RuntimeError(f'gearbox_sim refused {values}: {res[0][1]}')
            _wait(lambda: last['t'] is not None and last['t'] - last['t0'] >= point - 1e-6,
                  timeout_s, f'blocks up to {point:g} s', procs)
        time.sleep(1.5)  # recorder flushes at least every second
    finally:
        for p in (rec, gb):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
        executor.shutdown(timeout_sec=2)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return check_sample(output, duration_s, sample_rate_hz, block), ''.join(logs['recorder'])


def check_sample(path, duration_s, sample_rate_hz, block):
    """Every block recorded, sample times without gaps, the crack visible in true_modes."""
    with BagReader(path) as r:
        if r.recoveries:
            raise RuntimeError(f'sample bag unfinished: {r.recoveries[0]}')
        times, factors = [], []
        for topic, _, _, msg in r.read(['/gearbox/vibration', '/gearbox/true_modes']):
            if topic == '/gearbox/vibration':
                times.append(msg_to_table(msg, require=('time',))[0][:, 0])
            else:
                factors.append(msg_to_scalars(msg)['mesh_factor_sun_planet_1'])
        info = r.info()
    t = np.concatenate(times)
    expected = int(round(duration_s * sample_rate_hz / block))
    gaps = int(np.sum(np.abs(np.diff(t) - 1 / sample_rate_hz) > 1e-6))
    if len(times) != expected or gaps:
        raise RuntimeError(f'sample bag has {len(times)} of {expected} blocks, {gaps} gaps')
    if not (factors and factors[0] == 1.0 and abs(factors[-1] - CRACK_FACTOR) < 1e-12):
        raise RuntimeError(f'mesh factors in true_modes: {factors[:1]} .. {factors[-1:]}')
    return info


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split('\n\n', 1)[1])
    ap.add_argument('--output', default=os.path.join('bags', 'sample_gearbox_crack.mcap'))
    ap.add_argument('--duration', type=float, default=8.0, help='sim seconds (default 8)')
    ap.add_argument('--crack-at', type=float, default=4.0, help='sim time of the crack (default 4)')
    ap.add_argument('--sample-rate', type=float, default=5000.0, help='Hz (default 5000)')
    args = ap.parse_args(argv)
    info, log = make_sample(args.output, args.duration, args.crack_at, args.sample_rate)
    print(log.strip().splitlines()[-1] if log.strip() else '')
    print(format_info(info))
    return 0


if __name__ == '__main__':
    sys.exit(main())
