"""Across hosts over real DDS: gearbox, diagnostics and recorder on three network hosts.

The test builds three network namespaces joined by a private bridge
(test/netns_hosts.py: no route anywhere but that bridge), runs gearbox_sim in
one, diagnostics in another and the recorder in a third, with
ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, a random ROS_DOMAIN_ID and Fast DDS's
UDPv4 transport only (no shared memory, so every sample really crosses the
veth links). A checking client runs on the recorder's host (this file run
with ``--client``): it waits for the baseline, sets the Table 2 crack
(mesh_stiffness_factor 0.8) through the gearbox's SetParameters service and
waits for ERROR on /diagnostics. The recorder is then stopped and its bag read
with recording.reader.BagReader and, independently, with rosbags: vibration
blocks, the true_modes change and the ERROR status must all be in it.
"""
import json
import os
import random
import signal
import subprocess
import sys
import time

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import netns_hosts  # noqa: E402

HARDWARE_ID = 'gearbox_remote'
STATUS_SUFFIX = ': modal tracking'


# ----------------------------------------------------------------------------- client
def client(timeout_s):
    """Runs on one host: baseline -> crack via SetParameters -> ERROR; JSON lines on stdout."""
    import threading

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from cm_base.messages import level_name
    from cm_base.node_utils import spin_in_thread
    from cm_base.remote import try_set_parameters

    def say(**kw):
        print(json.dumps(kw), flush=True)

    rclpy.init()
    node = rclpy.create_node('multihost_client')
    latest = {}
    lock = threading.Lock()

    def on_diag(msg):
        for st in msg.status:
            if st.hardware_id == HARDWARE_ID and st.name.endswith(STATUS_SUFFIX):
                with lock:
                    latest.update(level=level_name(st.level), message=st.message, name=st.name,
                                  values={kv.key: kv.value for kv in st.values})

    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    spinner = spin_in_thread(ex)
    end = time.monotonic() + timeout_s

    def wait(pred, what):
        while time.monotonic() < end:
            with lock:
                snap = dict(latest)
            if snap and pred(snap):
                return snap
            time.sleep(0.1)
        say(step='timeout', waiting_for=what, last=latest)
        raise SystemExit(2)

    base = wait(lambda s: s['level'] == 'OK' and 'mode_1_baseline_hz' in s['values']
                and not s['message'].startswith('learning'), 'baseline')
    say(step='baseline', **base)
    ok, reason = try_set_parameters(node, 'gearbox_sim', {'mesh_stiffness_factor': 0.8},
                                    timeout_s=max(1.0, end - time.monotonic()))
    say(step='crack', results=[ok], reason=reason)
    err = wait(lambda s: s['level'] == 'ERROR', 'ERROR')
    say(step='error', **err)
    rclpy.try_shutdown()      # wakes the executor: spin() returns
    spinner.join(5)
    ex.shutdown(timeout_sec=2)
    node.destroy_node()
    return 0


# ----------------------------------------------------------------------------- test
def _dds_env(domain):
    env = dict(os.environ)
    env.pop('ROS_LOCALHOST_ONLY', None)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', ROS_DOMAIN_ID=str(domain),
               FASTDDS_BUILTIN_TRANSPORTS='UDPv4', RCUTILS_LOGGING_BUFFERED_STREAM='0')
    return env


def _cmd(name, params):
    from condition_monitoring_sim.graph import param_text
    cmd = [os.path.join(os.path.dirname(sys.executable), name), '--ros-args']
    for k, v in params.items():
        cmd += ['-p', f'{k}:={param_text(v)}']
    return cmd


def _rx_bytes(net, host):
    links = json.loads(subprocess.run(['ip', '-n', net.ns(host), '-s', '-j', 'link', 'show'],
                                      capture_output=True, text=True, check=True).stdout)
    return sum(li['stats64']['rx']['bytes'] for li in links if li['ifname'] != 'lo')


def _stop(proc, timeout_s=20):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


@pytest.mark.skipif(not netns_hosts.available(),
                    reason='needs root and iproute2 (ip netns) to build test hosts')
def test_crack_detected_and_recorded_across_hosts(tmp_path):
    from rosbags.highlevel import AnyReader

    from cm_base.messages import msg_to_scalars, msg_to_table
    from recording.reader import BagReader
    env = _dds_env(random.SystemRandom().randint(1, 101))
    bag = tmp_path / 'multihost.mcap'
    logs = {}

    def start(net, host, cmd):
        logs[host] = open(tmp_path / f'{host}.log', 'w')
        return net.popen(host, cmd, stdout=logs[host], stderr=subprocess.STDOUT, env=env)

    def log_text():
        out = []
        for host, f in logs.items():
            f.flush()
            out.append(f'--- {host}\n' + (tmp_path / f'{host}.log').read_text()[-2500:])
        return '\n'.join(out)

    with netns_hosts.HostNetwork(['gearbox', 'diag', 'rec']) as net:
        rec = start(net, 'rec', _cmd('recorder', {
            'output': str(bag), 'poll_period_s': 0.2,
            'topics': ['/gearbox/vibration', '/gearbox/true_modes', '/diagnostics']}))
        start(net, 'diag', _cmd('diagnostics', {
            'hardware_id': HARDWARE_ID, 'window_s': 3.0, 'baseline_windows': 2}))
        gearbox = start(net, 'gearbox', _cmd('gearbox_sim', {
            'publish_clock': False, 'real_time_factor': 1.0, 'seed': 7}))
        checker = net.popen('rec', [sys.executable, os.path.abspath(__file__), '--client', '150'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
        try:
            out, err = checker.communicate(timeout=180)
        except subprocess.TimeoutExpired:
            checker.kill()
            out, err = checker.communicate()
        steps = {}
        for line in out.splitlines():
            if line.startswith('{'):
                d = json.loads(line)
                steps[d['step']] = d
        assert checker.returncode == 0, f'{out}\n{err[-2000:]}\n{log_text()}'
        assert steps['crack']['results'] == [True]
        assert steps['error']['name'].endswith(STATUS_SUFFIX)
        assert float(steps['error']['values']['stiffness_ratio_estimate']) == \
            pytest.approx(0.8, abs=0.05)
        # Every block the diagnostics analysed crossed its host's veth link (UDP, no shared
        # memory): its link received at least their payload (100 x 6 float64 = 4.8 kB each).
        rx = _rx_bytes(net, 'diag')
        assert rx > int(steps['error']['values']['blocks_received']) * 4800, rx
        time.sleep(1.5)  # let the ERROR status and the last blocks reach the recorder
        assert _stop(rec) == 0, log_text()
        _stop(gearbox)
        for f in logs.values():
            f.close()
        assert gearbox.returncode == 0, log_text()

    # The recording made on the third host holds the whole story.
    with BagReader(str(bag)) as reader:
        msgs = list(reader.messages())
    by_topic = {}
    for m in msgs:
        by_topic.setdefault(m.topic, []).append(m)
    assert set(by_topic) == {'/gearbox/vibration', '/gearbox/true_modes', '/diagnostics'}
    blocks = [msg_to_table(m.decode()) for m in by_topic['/gearbox/vibration']]
    # the run lasts from before the crack to its ERROR (3-4 s of data after the crack;
    # the OK before it and the order of crack and ERROR are checked below)
    assert len(blocks) > 100                             # > 2 s of 5 kHz in blocks of 100
    t = [arr[:, cols.index('time')] for arr, cols in blocks]
    assert all(t[i + 1][0] > t[i][-1] for i in range(len(t) - 1)), 'blocks out of order'
    factors = [msg_to_scalars(m.decode()) for m in by_topic['/gearbox/true_modes']]
    meshes = [k for k in factors[0] if k.startswith('mesh_factor_')]
    assert meshes and all(factors[0][k] == pytest.approx(1.0) for k in meshes)
    cracked = [f for f in factors if all(f[k] == pytest.approx(0.8) for k in meshes)]
    assert cracked, 'true_modes change to factor 0.8 not recorded'
    assert cracked[0]['mode_1_hz'] / factors[0]['mode_1_hz'] == pytest.approx(0.8 ** 0.5, rel=1e-3)
    levels = [st.level for m in by_topic['/diagnostics'] for st in m.decode().status
              if st.hardware_id == HARDWARE_ID]
    assert b'\x00' in levels and b'\x02' in levels, levels
    # ERROR comes after the crack in the recording's log times
    t_crack = next(m.log_time_ns for m in by_topic['/gearbox/true_modes']
                   if all(msg_to_scalars(m.decode())[k] == pytest.approx(0.8) for k in meshes))
    t_error = min(m.log_time_ns for m in by_topic['/diagnostics']
                  if any(st.level == b'\x02' for st in m.decode().status))
    assert t_error > t_crack

    # rosbags (its own MCAP parser and CDR decoder) reads the same bag
    with AnyReader([bag]) as r:
        counts = {}
        error_seen = False
        for conn, _, raw in r.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == '/diagnostics':
                error_seen |= any(s.level == 2 for s in r.deserialize(raw, conn.msgtype).status)
    assert counts == {k: len(v) for k, v in by_topic.items()}
    assert error_seen


if __name__ == '__main__' and len(sys.argv) >= 2 and sys.argv[1] == '--client':
    from cm_base.rosenv import prepare_ros_environment
    prepare_ros_environment()
    sys.exit(client(float(sys.argv[2]) if len(sys.argv) > 2 else 120.0))
