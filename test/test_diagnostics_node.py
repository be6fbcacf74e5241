"""diagnostics node as a real process over real DDS (local-only, random domain).

The plant is the gearbox simulator core stepped in this test process and
published as labelled blocks on a namespaced gearbox/vibration, with /clock
(the node runs with use_sim_time). A stiffness factor 0.8 (paper Table 2)
must turn the status ERROR within 5 s of data, with the shifts in the
KeyValues; back to 1.0 plus ~/reset_baseline recovers; malformed messages are
counted and skipped; stopping the stream gives STALE.
"""
import re
import threading
import time

import numpy as np
import pytest
from conftest import wait_for
from hardening_support import StatusWatcher

from cm_base.messages import msg_to_table, seconds_to_time, table_to_msg

NS = '/plant'
TOPIC = NS + '/vibration_in'   # the node's gearbox/vibration, remapped
RTF = 4.0          # data published 4x faster than real time (paced, so no drops)
EPOCH = 1.7e9      # stamps = epoch + sim time, as PacedLoop does


class SimPublisher:
    """Steps GearboxSimulator in a thread and publishes blocks of 100 samples + /clock."""

    def __init__(self, node, n_planets=3, noise_rel=0.05):
        from gearbox_sim.model import GearboxParams
        from gearbox_sim.simulator import GearboxSimulator
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64MultiArray
        self.sim = GearboxSimulator(GearboxParams(n_planets=n_planets), 5000.0, seed=3,
                                    noise_rel=noise_rel)
        self.pub = node.create_publisher(Float64MultiArray, TOPIC, 200)
        self.clock = node.create_publisher(Clock, '/clock', 10)
        self._Clock = Clock
        self.lock = threading.Lock()
        self.running = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        self.running.set()
        self.thread.start()

    def stop(self):
        self.running.clear()
        self.thread.join(5)

    def now_s(self):
        with self.lock:
            return EPOCH + self.sim.sim_time_s

    def set_factor(self, f):
        """Set the uniform stiffness factor at the next block; returns its stream time."""
        with self.lock:
            self.sim.set_stiffness_factor(f)
            return EPOCH + self.sim.sim_time_s

    def _run(self):
        wall0 = time.monotonic()
        t_start = self.sim.sim_time_s
        while self.running.is_set():
            with self.lock:
                b = self.sim.step(100)
                t_sim = self.sim.sim_time_s
            b[:, 0] += EPOCH
            self.pub.publish(table_to_msg(b, self.sim.channel_names))
            self.clock.publish(self._Clock(clock=seconds_to_time(EPOCH + t_sim)))
            delay = wall0 + (t_sim - t_start) / RTF - time.monotonic()
            if delay > 0:
                time.sleep(delay)


# Shorter windows and segments than the defaults (benchmarked separately) keep the test
# short and tolerant of blocks lost upstream on a loaded machine (a gap costs one segment).
NODE_PARAMS = {'use_sim_time': True, 'window_s': 5.0, 'baseline_windows': 3, 'nperseg': 4096,
               'stale_timeout_s': 2.0, 'publish_period_s': 0.25, 'hardware_id': 'gearbox_test_1'}


def _float(kv, key):
    return float(kv[key])


def _mode_freqs(kv):
    return sorted(float(v) for k, v in kv.items() if re.fullmatch(r'mode_\d+_hz', k))


def _shifts(kv):
    return [float(v) for k, v in kv.items() if re.fullmatch(r'mode_\d+_shift_percent', k)]


def test_crack_error_recover_bad_input_and_stale(node_process, ros_node):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from std_srvs.srv import Trigger
    from cm_base.messages import msg_to_table
    diag = node_process('diagnostics', params=NODE_PARAMS,
                        ros_args=['-r', f'__ns:={NS}', '-r', f'gearbox/vibration:={TOPIC}'])
    watcher = StatusWatcher(ros_node, NS.lstrip('/') + '/diagnostics: modal tracking')
    tables = {}

    def keep(name):
        return lambda msg: tables.__setitem__(name, msg_to_table(msg))
    ros_node.create_subscription(Float64MultiArray, NS + '/gearbox/modal_estimate',
                                 keep('modes'), 10)
    ros_node.create_subscription(Float64MultiArray, NS + '/gearbox/frf', keep('frf'), 10)
    plant = SimPublisher(ros_node)
    assert watcher.wait(lambda s: s[0] == 'STALE', 30), diag.output()   # no input yet
    plant.start()
    try:
        st = watcher.wait(lambda s: s[0] == 'OK' and 'modes at baseline' in s[1], 90)
        assert st, (watcher.last(), diag.output())
        level, words, kv, _, hw, stamp = st
        assert hw == 'gearbox_test_1'
        assert abs(stamp - plant.now_s()) < 30.0          # use_sim_time: stamps follow /clock
        for key in ('mode_1_hz', 'mode_1_baseline_hz', 'mode_1_shift_percent',
                    'stiffness_ratio_estimate', 'windows_analysed', 'input_rate_hz'):
            assert key in kv, key
        assert abs(_float(kv, 'input_rate_hz') - 5000.0) < 1.0
        f_true = plant.sim.true_modes()[0]
        seen = _mode_freqs(kv)
        assert all(np.min(np.abs(f_true - f)) / f < 1e-3 for f in seen), (seen, f_true)
        # Labelled tables on gearbox/modal_estimate and gearbox/frf.
        assert wait_for(lambda: 'modes' in tables and 'frf' in tables, 20)
        modes, cols = tables['modes']
        assert cols[:5] == ['mode', 'freq_hz', 'damping_ratio', 'baseline_hz', 'shift_percent']
        np.testing.assert_allclose(np.sort(modes[:, 1]), seen, rtol=1e-3)
        frf, cols = tables['frf']
        assert cols[0] == 'freq_hz' and 'sun_magnitude' in cols and 'carrier_coherence' in cols
        peak = frf[np.argmax(frf[:, cols.index('sun_magnitude')]), 0]
        assert np.min(np.abs(f_true - peak)) < 2.0           # FRF peaks at a true mode
        # Thresholds are live parameters, checked for consistency.
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        cli = ros_node.create_client(SetParameters, NS + '/diagnostics/set_parameters')
        assert cli.wait_for_service(timeout_sec=10)
        res = cli.call(SetParameters.Request(parameters=[
            Parameter('warn_shift_percent', value=9.0).to_parameter_msg()]), timeout_sec=10)
        assert not res.results[0].successful and 'below' in res.results[0].reason
        res = cli.call(SetParameters.Request(parameters=[
            Parameter('window_s', value=3.0).to_parameter_msg()]), timeout_sec=10)
        assert not res.results[0].successful                  # read-only

        # Crack (Table 2 factor 0.8): ERROR within 5 s of data after onset.
        lost0 = _float(watcher.last()[2], 'input_lost_s')
        onset = plant.set_factor(0.8)
        st = watcher.wait(lambda s: s[0] == 'ERROR', 60)
        assert st, (watcher.last(), diag.output())
        st = watcher.wait(lambda s: s[0] == 'ERROR' and s[2]['level_since_s'] != 'nan'
                          and float(s[2]['window_end_s']) > float(s[2]['level_since_s']) + 1, 30)
        level, words, kv, _, hw, stamp = st
        raw = _float(kv, 'level_since_s') - onset
        # Data lost upstream (a publisher catching up in bursts overflows its DDS history
        # on a loaded machine) delays detection by the missing stream time: not counted.
        delay = raw - (_float(kv, 'input_lost_s') - lost0)
        assert raw > 0 and delay <= 5.0, (raw, delay, onset, [(k, kv.get(k)) for k in (
            'input_lost_s',
            'time_gaps', 'blocks_received', 'bad_input_total', 'window_length_s',
            'windows_analysed', 'level_since_s')], diag.output()[-3000:])
        expected = 100 * (np.sqrt(0.8) - 1)                # −10.56 %
        shifts = _shifts(kv)
        assert shifts and all(abs(s - expected) < 0.3 for s in shifts), (shifts, kv)
        assert abs(_float(kv, 'stiffness_ratio_estimate') - 0.8) < 0.01
        assert 'crack suspected' in words

        # Back to healthy: stays ERROR until the baseline is reset, then OK.
        plant.set_factor(1.0)
        client = ros_node.create_client(Trigger, NS + '/diagnostics/reset_baseline')
        assert client.wait_for_service(timeout_sec=10)
        time.sleep(1.0)
        res = client.call(Trigger.Request(), timeout_sec=10)
        assert res is not None and res.success
        assert watcher.wait(lambda s: 'learning baseline' in s[1], 30), watcher.last()
        st = watcher.wait(lambda s: s[0] == 'OK' and 'modes at baseline' in s[1], 90)
        assert st, (watcher.last(), diag.output())
        assert all(abs(s) < 0.2 for s in _shifts(st[2]))

        # Malformed input from another publisher: counted, skipped, node alive and not STALE.
        bad_pub = ros_node.create_publisher(Float64MultiArray, TOPIC, 10)
        names = plant.sim.channel_names
        good = table_to_msg(np.ones((10, len(names))), names)
        three_dims = table_to_msg(np.ones((10, len(names))), names)
        three_dims.layout.dim.append(MultiArrayDimension(label='x', size=1, stride=1))
        missing = table_to_msg(np.ones((10, len(names) - 1)), names[:-1])
        nan_block = table_to_msg(np.full((10, len(names)), np.nan), names)
        old_time = good                                     # time 1 s: far behind the stream
        empty = table_to_msg(np.zeros((0, len(names))), names)
        for _ in range(3):
            for m in (three_dims, missing, nan_block, old_time, empty):
                bad_pub.publish(m)
            time.sleep(0.2)
        keys = ['bad_input_layout', 'bad_input_missing_channel', 'bad_input_non_finite',
                'bad_input_non_monotonic_time', 'bad_input_empty_block']
        st = watcher.wait(lambda s: all(int(s[2].get(k, 0)) >= 1 for k in keys), 30)
        assert st, (watcher.last(), diag.output())
        assert st[0] in ('OK', 'WARN') and diag.alive()
        assert 'bad input' in st[1]
        assert 'bad input skipped' in diag.output()
    finally:
        plant.stop()
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-6000:])
        print('--- last statuses ---', *watcher.history[-5:], sep='\n')
    st = watcher.wait(lambda s: s[0] == 'STALE', 20)
    assert st and 'no input' in st[1]
    assert diag.alive()
    assert diag.stop() == 0


def _start_joint_states(pub, joints, blocks, rtf=2.0):
    """Publish (times s, positions (n, joints)) blocks as one JointState per sample
    (stamped EPOCH + time) from a thread, paced at ``rtf`` x real time; (thread, stop)."""
    from sensor_msgs.msg import JointState
    stop = threading.Event()

    def run():
        wall0 = time.monotonic()
        t_first = None
        for times, rows in blocks:
            if stop.is_set():
                return
            t_first = times[0] if t_first is None else t_first
            for t_s, row in zip(times, rows):
                msg = JointState(name=joints, position=np.asarray(row, float).tolist())
                msg.header.stamp = seconds_to_time(EPOCH + t_s)
                pub.publish(msg)
            delay = wall0 + (times[-1] - t_first) / rtf - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, stop


def self_configured_joint_state_node(node_process, ros_node, joints, topic, fs, data):
    """A diagnostics node given only input_type and joint_names, remapped to ``topic``,
    fed ``data`` (n, joints) at ``fs`` as JointState from a thread;
    (node process, StatusWatcher, thread, stop event)."""
    from sensor_msgs.msg import JointState
    diag = node_process('diagnostics', params={'input_type': 'joint_state',
                                               'joint_names': joints},
                        ros_args=['-r', f'joint_states:={topic}'])
    watcher = StatusWatcher(ros_node)
    pub = ros_node.create_publisher(JointState, topic, 1000)
    wait_for(lambda: pub.get_subscription_count() > 0, 20)
    t = np.arange(len(data)) / fs
    th, stop = _start_joint_states(pub, joints, ((t[k:k + 50], data[k:k + 50])
                                                 for k in range(0, len(data), 50)))
    return diag, watcher, th, stop


@pytest.mark.parametrize('n_planets', [3])
def test_output_only_joint_state_input(node_process, ros_node, n_planets):
    """Robot-stack input: sensor_msgs/JointState, no measured input → SSI-cov, remapped topic."""
    from sensor_msgs.msg import JointState
    from gearbox_sim.model import GearboxParams
    from gearbox_sim.simulator import GearboxSimulator
    joints = ['sun', 'planet_1', 'carrier']
    diag = node_process('diagnostics', params={
        'input_type': 'joint_state', 'joint_names': joints, 'joint_field': 'position',
        'window_s': 5.0, 'baseline_windows': 2, 'stale_timeout_s': 5.0, 'nperseg': 2048,
        'publish_period_s': 0.25, 'warn_shift_percent': 1.0},
        ros_args=['-r', 'joint_states:=/robot/joint_states'])
    watcher = StatusWatcher(ros_node)
    pub = ros_node.create_publisher(JointState, '/robot/joint_states', 1000)
    sim = GearboxSimulator(GearboxParams(n_planets=n_planets), 1000.0, seed=5, noise_rel=0.02)
    cols = [sim.channel_names.index(j) for j in joints]
    wait_for(lambda: pub.get_subscription_count() > 0, 20)

    def blocks():
        while True:
            b = sim.step(200)
            yield b[:, 0], b[:, cols]
    th, stop = _start_joint_states(pub, joints, blocks())
    try:
        st = watcher.wait(lambda s: s[0] == 'OK' and 'modes at baseline' in s[1], 120)
        assert st, (watcher.last(), diag.output())
        kv = st[2]
        assert kv['method'] == 'ssi'
        assert abs(_float(kv, 'input_rate_hz') - 1000.0) < 1.0
        f_true = sim.true_modes()[0]
        seen = _mode_freqs(kv)
        assert seen and all(np.min(np.abs(f_true - f)) / f < 5e-3 for f in seen), (seen, f_true)
    finally:
        stop.set()
        th.join(5)
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-6000:])
    assert diag.alive()


def _set_params(node, target, **values):
    """rcl_interfaces SetParameters on another node (what `ros2 param set` calls)."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = node.create_client(SetParameters, f'{target}/set_parameters')
    assert client.wait_for_service(timeout_sec=20), target
    req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                            for k, v in values.items()])
    res = client.call(req, timeout_sec=20)
    assert res is not None and all(r.successful for r in res.results), res
    node.destroy_client(client)


def test_with_gearbox_sim_process(node_process, ros_node):
    """gearbox_sim + diagnostics processes: ros2-param-set crack → ERROR with shifts; healthy
    again + ~/reset_baseline → OK; gearbox stopped → STALE. The simulator is paced at 5x real
    time (at real_time_factor 0 it outruns any subscriber; the node would then count time gaps
    and restart its windows) and is the /clock source for both nodes."""
    from cm_base.messages import msg_to_scalars
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    from std_srvs.srv import Trigger
    truth, lock = [], threading.Lock()

    def on_truth(msg):
        with lock:
            truth.append(msg_to_scalars(msg))
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ros_node.create_subscription(Float64MultiArray, '/gb/gearbox/true_modes', on_truth, latched)
    watcher = StatusWatcher(ros_node, 'gb/diagnostics: modal tracking')
    # the tracking task alone: a load WARN of the node must not hide its 'learning'
    tracking = StatusWatcher(ros_node, 'gb/diagnostics: modal tracking', task=True)
    gear = node_process('gearbox_sim', params={'real_time_factor': 5.0, 'noise_rel': 0.05,
                                               'publish_clock': True, 'seed': 11},
                        ros_args=['-r', '__ns:=/gb'])
    diag = node_process('diagnostics', params={**NODE_PARAMS, 'hardware_id': 'gb'},
                        ros_args=['-r', '__ns:=/gb'])
    try:
        st = watcher.wait(lambda s: s[0] == 'OK' and 'modes at baseline' in s[1], 120)
        assert st, (watcher.last(), gear.output(), diag.output())
        lost0 = _float(watcher.last()[2], 'input_lost_s')
        _set_params(ros_node, '/gb/gearbox_sim', mesh_stiffness_factor=0.8)
        st = watcher.wait(lambda s: s[0] == 'ERROR' and s[2]['level_since_s'] != 'nan'
                          and float(s[2]['window_end_s']) > float(s[2]['level_since_s']) + 1, 60)
        assert st, (watcher.last(), diag.output())
        with lock:
            onset = next(t['time'] for t in truth
                         if abs(t['mesh_factor_sun_planet_1'] - 0.8) < 1e-9)
            f_cracked = sorted(v for k, v in truth[-1].items() if re.fullmatch(r'mode_\d+_hz', k))
        kv = st[2]
        raw = float(kv['level_since_s']) - onset
        delay = raw - (_float(kv, 'input_lost_s') - lost0)    # minus data lost upstream
        assert raw > 0 and delay <= 5.0, (raw, delay, kv, onset, diag.output()[-3000:])
        # the shifts and frequencies of a window wholly after the step (the first windows
        # at ERROR may still hold data from before it, and by how much depends on the load)
        after = onset + _float(kv, 'config_window_s') + _float(kv, 'config_hop_s')
        st = watcher.wait(lambda s: s[0] == 'ERROR' and float(s[2]['window_end_s']) >= after, 60)
        assert st, (watcher.last(), after)
        kv = st[2]
        assert all(abs(s - 100 * (np.sqrt(0.8) - 1)) < 0.3 for s in _shifts(kv)), kv
        assert all(np.min(np.abs(np.array(f_cracked) - f)) / f < 3e-3 for f in _mode_freqs(kv)
                   if np.isfinite(f)), (_mode_freqs(kv), f_cracked)
        _set_params(ros_node, '/gb/gearbox_sim', mesh_stiffness_factor=1.0)
        time.sleep(1.0)
        client = ros_node.create_client(Trigger, '/gb/diagnostics/reset_baseline')
        assert client.wait_for_service(timeout_sec=10)
        assert client.call(Trigger.Request(), timeout_sec=10).success
        assert tracking.wait(lambda s: 'learning baseline' in s[1], 30), tracking.last()
        st = tracking.wait(lambda s: s[0] == 'OK' and 'modes at baseline' in s[1], 120)
        assert st, (tracking.last(), diag.output())
        assert gear.stop() == 0
        st = watcher.wait(lambda s: s[0] == 'STALE', 20)
        assert st, watcher.last()
        assert diag.alive()
    finally:
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-6000:])
        print('--- gearbox_sim log ---\n' + gear.output()[-3000:])
        print('--- last statuses ---', *watcher.history[-5:], sep='\n')


def test_analysis_queue_bounded_in_bytes(rclpy_context):
    """With the analysis thread stopped, blocks queue up to queue_mb and the rest are counted
    as analysis_overload drops, not held (a block count alone does not bound memory)."""
    from rclpy.parameter import Parameter
    from diagnostics.node import DiagnosticsNode
    from gearbox_sim.model import GearboxParams
    from gearbox_sim.simulator import GearboxSimulator
    sim = GearboxSimulator(GearboxParams(), 5000.0, seed=1, noise_rel=0.05)
    node = DiagnosticsNode(parameter_overrides=[Parameter('queue_mb', value=1.0)])
    try:
        node.autostart()                               # configure + activate, in-process
        node._lane.hold()                              # nothing drains the queue now
        for _ in range(8):
            b = sim.step(5000)                          # 1 s of 5 kHz data: ~280 kB
            node._on_block(table_to_msg(b, sim.channel_names))   # the subscription callback
        st = node.status()
        kv = {v.key: v.value for v in st.values}
        level = st.level[0] if isinstance(st.level, bytes) else st.level
        message = st.message
    finally:
        node.close()
        node.destroy_node()
    queued, queued_mb = int(kv['analysis_backlog_blocks']), float(kv['analysis_backlog_mb'])
    # it says so: overloaded (dropped blocks), with the stream time still waiting
    assert 'analysis overloaded' in message and level == 1, (level, message)
    assert 0.0 < float(kv['analysis_backlog_s']) <= 8.0
    assert kv['blocks_received'] == '8'
    assert 1 <= queued < 8 and int(kv['bad_input_analysis_overload']) == 8 - queued
    assert queued_mb <= 1.0 < queued_mb * (queued + 1) / queued   # full: one more would not fit


def test_analysis_behind_by_more_than_a_window_warns(rclpy_context):
    """A process that cannot keep up says so: with the analysis held, 12 s of stream wait
    in the queue (window 10 s, nothing dropped) and the status is WARN 'analysis behind',
    never a shift; once drained it is not."""
    from diagnostics.node import DiagnosticsNode
    from gearbox_sim.model import GearboxParams
    from gearbox_sim.simulator import GearboxSimulator
    sim = GearboxSimulator(GearboxParams(), 5000.0, seed=1, noise_rel=0.05)
    node = DiagnosticsNode()
    try:
        node.autostart()
        node._lane.hold()
        for _ in range(12):
            node._on_block(table_to_msg(sim.step(5000), sim.channel_names))
        st = node.status()
        level = st.level[0] if isinstance(st.level, bytes) else st.level
        kv = {v.key: v.value for v in st.values}
        assert level == 1 and 'analysis behind the input by' in st.message, st.message
        assert 10.0 < float(kv['analysis_backlog_s']) <= 12.0
        assert int(kv.get('bad_input_analysis_overload', 0)) == 0
        assert float(kv['analysis_cpu_ms_per_s']) == 0.0    # nothing analysed yet
        node._lane.hold(False)
        assert wait_for(lambda: node._lane.qsize() == 0, 30)
        st = node.status()
        assert 'analysis behind' not in st.message
        # the analysis thread's CPU per stream second, of the last 10 s of stream: a
        # default monitor takes ~5-20 ms per second of 5 kHz stream on this machine
        cpu = float({v.key: v.value for v in st.values}['analysis_cpu_ms_per_s'])
        assert 0.5 < cpu < 500.0, cpu
    finally:
        node.close()
        node.destroy_node()


def test_joint_state_chain_self_configured_identifies_stays_ok_then_flags(node_process,
                                                                          ros_node):
    """A robot stack's stream the project did not simulate: a 3-joint spring-mass chain
    (scipy, 2 % damping, modes 14/40/57 Hz) at 500 Hz as sensor_msgs/JointState. The node
    gets only input_type, joint_names and a remap: band, segments, hop, SSI orders and
    baseline come from the stream. It identifies the modes, stays OK on the healthy
    chain, reports the configuration in effect, then flags the first spring losing 20 %."""
    from chain_support import chain, simulate_chain
    fs = 500.0
    joints = ['hip', 'knee', 'ankle']
    M, K, C, f_true = chain(3, 4e4)
    _, healthy = simulate_chain(M, K, C, fs, 36.0, seed=21)
    M2, K2, C2, f_weak = chain(3, 4e4, stiffness_factor=0.8)
    _, weak = simulate_chain(M2, K2, C2, fs, 40.0, seed=22)
    data = np.vstack([healthy, weak])
    t_switch = EPOCH + len(healthy) / fs
    diag, watcher, th, stop = self_configured_joint_state_node(
        node_process, ros_node, joints, '/arm/joint_states', fs, data)
    try:
        st = watcher.wait(lambda s: s[0] == 'OK' and 'modes at baseline' in s[1], 60)
        assert st, (watcher.last(), diag.output())
        kv = st[2]
        assert kv['method'] == 'ssi'
        assert abs(_float(kv, 'config_band_max_hz') - 200.0) < 1.0        # 0.4 fs, derived
        assert 'band_hz' in kv['config_derived'] and 'nperseg' in kv['config_derived']
        seen = _mode_freqs(kv)
        # within 2 %, or within 4 of the window's own standard uncertainty: the 14 Hz mode
        # (0.57 Hz wide) scatters ~2 % between short windows, and which window the first OK
        # status holds depends on timing
        sigma = {float(kv[k]): float(kv[k.replace('_hz', '_freq_std_hz')])
                 for k in kv if re.fullmatch(r'mode_\d+_hz', k)}
        assert len(seen) >= 2 and all(np.min(np.abs(f_true - f)) < max(0.02 * f, 4 * sigma[f])
                                      for f in seen), (seen, sigma, f_true)
        # healthy until the switch: no status leaves OK once the baseline is there
        ok_until = watcher.wait(lambda s: float(s[2].get('window_end_s', 0)) >= t_switch - 1.0,
                                60)
        assert ok_until, watcher.last()
        healthy_st = [s for s in watcher.since(0.0) if float(s[2].get('window_end_s', 0))
                      <= t_switch and 'learning' not in s[1] and s[0] != 'STALE']
        assert healthy_st and all(s[0] == 'OK' for s in healthy_st), \
            [s[:2] for s in healthy_st if s[0] != 'OK']
        flagged = watcher.wait(lambda s: s[0] in ('WARN', 'ERROR') and 'blind' not in s[1], 60)
        assert flagged, (watcher.last(), diag.output()[-3000:])
        assert float(flagged[2]['window_end_s']) - t_switch < 30.0
    finally:
        stop.set()
        th.join(5)
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-6000:])
    assert diag.alive()


def test_two_measured_inputs_through_the_node(rclpy_context):
    """input_channel 'f1,f2': the node hands both inputs to the monitor (multi-input H1 /
    LSCF), finds the chain's three modes, and publishes each input's FRF per response with
    the multiple coherence. In-process: the subscription callback gets real messages."""
    import threading
    from rclpy.parameter import Parameter
    from diagnostics.node import DiagnosticsNode
    from test_diagnostics_frf import _two_input_chain
    fs = 1000.0
    (_, _, _, f_true), u, y = _two_input_chain(fs, 100.0, seed=6)
    names = ['time', 'f1', 'f2', 'x1', 'x2', 'x3']
    table = np.column_stack([np.arange(len(u)) / fs + 100.0, u, y])
    node = DiagnosticsNode(parameter_overrides=[Parameter('input_channel', value='f1,f2'),
                                                Parameter('window_s', value=30.0)])
    frfs, got = [], threading.Event()

    def keep(msg):
        frfs.append(msg)
        got.set()
    import rclpy
    from std_msgs.msg import Float64MultiArray
    listener = rclpy.create_node('frf_listener')   # the node sends its FRF to takers only
    listener.create_subscription(Float64MultiArray, '/gearbox/frf', lambda m: None, 10)
    try:
        node.autostart()
        node.pub_frf.publish = keep          # what the node would send on gearbox/frf
        assert wait_for(lambda: node.pub_frf.get_subscription_count() > 0, 10)
        for k in range(0, len(table), 500):
            node._on_block(table_to_msg(table[k:k + 500], names))
        assert wait_for(lambda: node.monitor is not None and node.last_result is not None
                        and node._lane.qsize() == 0 and got.is_set(), 120)
        assert node.monitor.n_inputs == 2 and node.monitor.channel_names[:2] == ['f1', 'f2']
        kv = {v.key: v.value for v in node.status().values}
    finally:
        node.close()
        node.destroy_node()
        listener.destroy_node()
    found = sorted(float(v) for k, v in kv.items()
                   if k.startswith('mode_') and k.endswith('_hz') and k.count('_') == 2)
    for ft in f_true:
        assert min(abs(f - ft) / ft for f in found) < 0.01, (f_true, found)
    table_frf, cols = msg_to_table(frfs[-1])
    assert {'x1_per_f1_magnitude', 'x1_per_f2_phase_rad', 'x3_coherence'} <= set(cols), cols
    f, coh = table_frf[:, cols.index('freq_hz')], table_frf[:, cols.index('x2_coherence')]
    assert 0.0 <= coh.min() and coh.max() <= 1.0
    for ft in f_true:   # both forces measured: the response is explained near every mode
        assert np.median(coh[np.abs(f - ft) < 2.0]) > 0.8, (ft, coh[np.abs(f - ft) < 2.0])
