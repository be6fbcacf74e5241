"""gearbox_sim as a real process over real DDS (local only, random domain: conftest).

Checks the topic contract of ARCHITECTURE §4 (block layout, channel labels,
continuous sample times, publishing rate, /clock, joint states, true modes),
runtime parameter changes through the rcl_interfaces SetParameters service
(what `ros2 param set` calls), refusals with reasons, and clean shutdown.
"""
import math
import signal
import subprocess
import threading
import time
import uuid

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from cm_base.remote import set_remote_parameters
from cm_base.messages import msg_to_scalars, msg_to_table, time_to_seconds
from conftest import executable, wait_for
from gearbox_sim.model import GearboxParams, modal_analysis

CHANNELS = ['time', 'input_torque', 'sun', 'planet_1', 'planet_2', 'planet_3', 'carrier']


class Collector:
    """Keeps every message of a topic with its receive time (wall clock, s since the epoch)."""

    def __init__(self, node, msg_type, topic, qos=1000):
        self.items = []
        self._lock = threading.Lock()
        node.create_subscription(msg_type, topic, self._cb, qos)

    def _cb(self, msg):
        with self._lock:
            self.items.append((time.time(), msg))

    def __len__(self):
        with self._lock:
            return len(self.items)

    def snapshot(self):
        with self._lock:
            return list(self.items)


def latched():
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def model_hz(factor=1.0):
    m = modal_analysis(GearboxParams(), factor)
    return m.freq_hz[m.flexible]


def start_gearbox(node_process, **params):
    """gearbox_sim in a namespace of its own, /clock remapped into it: other test sessions
    that happen to share the DDS domain cannot mix their streams into ours."""
    ns = f'/t{uuid.uuid4().hex[:12]}'
    proc = node_process('gearbox_sim', params=params,
                        ros_args=['-r', f'__ns:={ns}', '-r', f'/clock:={ns}/clock'])
    return proc, ns


def subscribe_all(ros_node, ns):
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    return {
        'vib': Collector(ros_node, Float64MultiArray, f'{ns}/gearbox/vibration'),
        'js': Collector(ros_node, JointState, f'{ns}/gearbox/joint_states'),
        'modes': Collector(ros_node, Float64MultiArray, f'{ns}/gearbox/true_modes', latched()),
        'clock': Collector(ros_node, Clock, f'{ns}/clock'),
    }


def test_help_lists_parameters_and_topics():
    res = subprocess.run([executable('gearbox_sim'), '--help'], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    for word in ('gearbox/vibration', 'gearbox/joint_states', 'gearbox/true_modes', '/clock',
                 'sample_rate_hz', 'block_size', 'real_time_factor', 'mesh_stiffness_factor',
                 'mesh_factors', 'crack_depth', 'backlash_mm', 'noise_rel', 'sun_inertia',
                 'torque_psd_nm2_per_hz', 'N^2*m^2/Hz', 'torque_band_high_hz', 'mesh_wave',
                 'contact_ratio'):
        assert word in res.stdout, word


@pytest.mark.parametrize('fs,block', [(5000.0, 100), (20000.0, 400)], ids=['5kHz', '20kHz'])
def test_stream_layout_timestamps_rate_and_clock(node_process, ros_node, fs, block):
    proc, ns = start_gearbox(node_process, sample_rate_hz=fs, block_size=block,
                             real_time_factor=1.0, publish_clock=True, noise_rel=0.01)
    subs = subscribe_all(ros_node, ns)
    assert wait_for(lambda: len(subs['vib']) > 0, 60), proc.output()
    # measure over a window of wall time once the stream runs, then give late
    # deliveries (reliable DDS retransmits after a lost packet) time to arrive
    window_s = 4.0
    w0 = time.time() + 0.5
    w1 = w0 + window_s
    wait_for(lambda: False, w1 - time.time() + 2.0)
    assert proc.alive(), proc.output()
    items = subs['vib'].snapshot()

    tables = []
    for _, msg in items:
        table, cols = msg_to_table(msg, row_label='samples')
        assert cols == CHANNELS
        assert msg.layout.dim[0].size == block and msg.layout.dim[1].size == len(CHANNELS)
        assert np.all(np.isfinite(table))
        tables.append(table)
    times = np.concatenate([t[:, 0] for t in tables])
    # one continuous record: every step is 1/fs (float64 at ~1.8e9 s resolves ~0.24 us)
    dt = np.diff(times)
    bad = np.flatnonzero(np.abs(dt - 1 / fs) > 1e-6)
    assert bad.size == 0, [(i, dt[i], times[i] - times[0], times[i] - w0) for i in bad]

    # rate 1, by count: sample times are ROS times that track the wall clock at
    # real_time_factor 1, so the blocks that start inside the wall window are
    # the ones published in it
    first = np.array([tab[0, 0] for tab in tables])
    in_window = np.count_nonzero((first >= w0) & (first < w1))
    expected = window_s * fs / block
    assert abs(in_window / expected - 1) < 0.05, (in_window, expected)
    # rate 2, by timing: the time column against the wall clock at receipt;
    # delivery only adds delay, so the least-delayed block near each end of the
    # window gives the node's pace (jitter cancels, stalls do not bias it)
    recv = np.array([t for t, _ in items])
    lag = recv - first  # a block goes out when its interval starts (PacedLoop sleeps after)
    head = (first >= w0) & (first < w0 + 1.0)
    tail = (first >= w1 - 1.0) & (first < w1)
    i, j = np.flatnonzero(head)[np.argmin(lag[head])], np.flatnonzero(tail)[np.argmin(lag[tail])]
    pace = (first[j] - first[i]) / (recv[j] - recv[i])
    assert abs(pace - 1.0) < 0.05, pace
    assert abs(lag[i]) < 1.0 and abs(lag[j]) < 1.0, (lag[i], lag[j])

    # body columns carry vibration, input torque its mean plus fluctuation
    allrows = np.vstack(tables)
    assert np.all(allrows[:, 2:].std(axis=0) > 0)
    assert abs(allrows[:, 1].mean() - 100.0) < 5.0

    # /clock: sim time of the next block, monotonic, matching the sample times
    clocks = np.array([time_to_seconds(m.clock) for _, m in subs['clock'].snapshot()])
    assert clocks.size > 50 and np.all(np.diff(clocks) > 0)
    ends = first + block / fs
    near = np.abs(clocks[:, None] - ends[None, :]).min(axis=0)
    assert np.median(near) < 1e-6

    # joint states: one per block, named bodies, stamped with the last sample's time
    js = [m for _, m in subs['js'].snapshot()]
    assert js and list(js[-1].name) == CHANNELS[2:]
    assert len(js[-1].position) == 5 and len(js[-1].velocity) == 5
    stamps = np.array([time_to_seconds(m.header.stamp) for m in js])
    last_rows = np.array([tab[-1, 0] for tab in tables])
    stamps = stamps[(stamps >= last_rows[0]) & (stamps <= last_rows[-1])]
    assert stamps.size > 50
    assert np.max(np.abs(stamps[:, None] - last_rows[None, :]).min(axis=1)) < 1e-6

    # true modes: the model's natural frequencies, healthy factors
    assert wait_for(lambda: len(subs['modes']) > 0, 10)
    row = msg_to_scalars(subs['modes'].snapshot()[-1][1])
    hz = [row[f'mode_{i}_hz'] for i in range(1, 5)]
    assert np.allclose(hz, model_hz(1.0), rtol=1e-9)
    assert [row[f'mesh_factor_sun_planet_{j}'] for j in (1, 2, 3)] == [1.0, 1.0, 1.0]


def test_runtime_changes_and_refusals(node_process, ros_node):
    proc, ns = start_gearbox(node_process, real_time_factor=1.0, block_size=250)
    subs = subscribe_all(ros_node, ns)
    target = f'{ns}/gearbox_sim'
    assert wait_for(lambda: len(subs['modes']) > 0 and len(subs['vib']) > 0, 60), proc.output()

    # Table 2: factor 0.8 -> 850.2 and 941.0 rad/s
    res = set_remote_parameters(ros_node, target, {'mesh_stiffness_factor': 0.8})
    assert res == [(True, '')], res

    def cracked():
        row = msg_to_scalars(subs['modes'].snapshot()[-1][1])
        return row if row['mesh_factor_ring_planet_1'] == pytest.approx(0.8) else None
    row = wait_for(cracked, 10)
    assert row, subs['modes'].snapshot()[-1]
    omega = 2 * math.pi * np.array([row[f'mode_{i}_hz'] for i in range(1, 5)])
    assert omega[0] == pytest.approx(850.2, abs=0.1)
    assert omega[1] == pytest.approx(850.2, abs=0.1)
    assert omega[2] == pytest.approx(941.0, abs=0.1)
    assert np.allclose(omega / (2 * math.pi), model_hz(0.8), rtol=1e-9)

    # the change took effect within one block: stream continues, time still continuous
    t_change = row['time']
    n = len(subs['vib'])
    assert wait_for(lambda: len(subs['vib']) > n + 3, 20)

    # impossible values are refused with the core's reason; nothing changes
    bad = [({'planet_inertia': 0.0}, 'planet_inertia'),            # zero inertia
           ({'mesh_stiffness_factor': -1.0}, 'out of range'),      # negative stiffness
           ({'mesh_stiffness': 1e5}, 'too low'),                    # modes above fs / 4
           ({'sample_rate_hz': 600.0}, 'too low'),                  # sample rate too low
           ({'mesh_factors': [1.0, 0.5]}, '6 values'),              # wrong length
           ({'crack_mesh': 'sun_planet_9'}, 'crack mesh'),          # no such mesh
           ({'mesh_wave': 'square'}, 'one of rectangular, cosine'),   # no such wave
           ({'radii': 'pitch'}, 'radii'),                            # no such lever arms
           ({'contact_ratio': 2.5}, 'out of range'),                 # more than double contact
           ({'torque_band_low_hz': 3000.0}, 'torque band'),          # above Nyquist (2.5 kHz)
           ({'torque_psd_nm2_per_hz': -1.0}, 'out of range'),
           ({'n_planets': 4}, 'read-only')]
    for change, reason in bad:
        res = set_remote_parameters(ros_node, target, change)
        assert len(res) == 1 and not res[0][0], (change, res)
        assert reason in res[0][1], (change, res)
    assert proc.alive(), proc.output()
    n = len(subs['vib'])
    assert wait_for(lambda: len(subs['vib']) > n + 3, 20), 'stream stopped after a refusal'
    row = msg_to_scalars(subs['modes'].snapshot()[-1][1])
    assert row['time'] >= t_change
    assert row['mesh_factor_sun_planet_1'] == pytest.approx(0.8)
    assert row['mode_3_hz'] * 2 * math.pi == pytest.approx(941.0, abs=0.1)

    # a set of changes is all or nothing: a valid factor with a bad inertia is refused whole
    res = set_remote_parameters(ros_node, target,
                                {'mesh_stiffness_factor': 0.5, 'sun_inertia': 0.0},
                                atomic=True)
    assert res == [(False, res[0][1])] and 'sun_inertia' in res[0][1], res
    # per-mesh weakening of one planet splits the planet pair (ARCHITECTURE §5)
    res = set_remote_parameters(ros_node, target,
                                {'mesh_factors': [1.0, 1.0, 0.5, 1.0, 1.0, 1.0]})
    assert res == [(True, '')], res
    row = wait_for(lambda: (lambda r: r if r['mesh_factor_sun_planet_3'] == pytest.approx(0.4)
                            else None)(msg_to_scalars(subs['modes'].snapshot()[-1][1])), 10)
    assert row, msg_to_scalars(subs['modes'].snapshot()[-1][1])
    assert row['mode_2_hz'] - row['mode_1_hz'] > 1.0

    # vibration blocks stayed one continuous record through all of it
    tables = [msg_to_table(m)[0] for _, m in subs['vib'].snapshot()]
    times = np.concatenate([t[:, 0] for t in tables])
    d = np.diff(times)
    bad = np.flatnonzero(np.abs(d - 1 / 5000.0) > 1e-6)
    assert bad.size == 0, [(i, d[i], times[i] - times[0]) for i in bad]

    # crack schedule at run time: a whole-mesh crack growing from 0.3 at 0.1 per sim
    # second on sun_planet_1 (static factor 0.8 there); true_modes follows the growth
    sim_now = row['time'] - (tables[0][0, 0])  # sim seconds since the first block we saw
    res = set_remote_parameters(ros_node, target, {
        'crack_mesh': 'sun_planet_1', 'crack_depth': 0.3, 'crack_localized': False,
        'crack_growth_per_s': 0.1, 'crack_onset_s': 0.0}, atomic=True)
    assert res == [(True, '')], res

    def crack_factor():
        r = msg_to_scalars(subs['modes'].snapshot()[-1][1])
        return r['mesh_factor_sun_planet_1'] / 0.8
    assert wait_for(lambda: crack_factor() < 0.7 - 0.1 * sim_now, 10), crack_factor()
    f1 = crack_factor()
    assert wait_for(lambda: crack_factor() < f1 - 0.05, 10), (f1, crack_factor())  # it grows
    # backlash on: the nonlinear integrator takes over between two blocks, stream goes on
    res = set_remote_parameters(ros_node, target, {'backlash_enabled': True, 'noise_rel': 0.02})
    assert res == [(True, ''), (True, '')], res
    n = len(subs['vib'])
    assert wait_for(lambda: len(subs['vib']) > n + 5, 20)
    assert np.all(np.isfinite(msg_to_table(subs['vib'].snapshot()[-1][1])[0]))

    # the sample rate changes at run time too: the next block comes at the new rate,
    # time running on without a jump
    n = len(subs['vib'])
    res = set_remote_parameters(ros_node, target, {'sample_rate_hz': 10000.0})
    assert res == [(True, '')], res
    assert wait_for(lambda: len(subs['vib']) > n + 5, 20)
    tables = [msg_to_table(m)[0] for _, m in subs['vib'].snapshot()[n - 1:]]
    times = np.concatenate([t[:, 0] for t in tables])
    d = np.diff(times)
    assert np.all(np.isclose(d, 1e-4, rtol=0, atol=1e-6) | np.isclose(d, 2e-4, rtol=0, atol=1e-6))
    assert np.allclose(np.diff(tables[-1][:, 0]), 1e-4, rtol=0, atol=1e-6)
    assert tables[-1].shape == (250, 7)


def test_mean_rotation_in_joint_states_and_not_in_vibration(node_process, ros_node):
    proc, ns = start_gearbox(node_process, real_time_factor=2.0, block_size=500,
                             input_speed_rpm=600.0, mean_rotation=True)
    subs = subscribe_all(ros_node, ns)
    assert wait_for(lambda: len(subs['js']) > 20 and len(subs['vib']) > 20, 60), proc.output()
    js = [m for _, m in subs['js'].snapshot()]
    t = np.array([time_to_seconds(m.header.stamp) for m in js])
    pos = np.array([m.position for m in js])
    vel = np.array([m.velocity for m in js])
    w_sun = 600.0 * 2 * math.pi / 60
    ratio = 2 * 92.5 * math.cos(math.radians(24.6)) / 40.5   # the model's sun/carrier
    # the sun turns at the input speed, the carrier ratio times slower; vibration (< 1e-3 rad)
    # rides on top
    assert np.abs(np.diff(pos[:, 0]) - w_sun * np.diff(t)).max() < 1e-3
    assert np.abs(np.diff(pos[:, -1]) - w_sun / ratio * np.diff(t)).max() < 1e-3
    # velocities: the steady speeds plus vibration velocities of ~0.05 rad/s rms
    assert np.abs(vel[:, 0] - w_sun).max() < 1.0 and np.abs(vel[:, -1] * ratio - w_sun).max() < 1.0
    assert abs(vel[:, 0].mean() - w_sun) < 0.1 and abs(vel[:, -1].mean() * ratio - w_sun) < 0.1
    # the stream the diagnostics read is vibration only
    table = np.vstack([msg_to_table(m)[0] for _, m in subs['vib'].snapshot()])
    assert np.abs(table[:, 2:]).max() < 1e-3
    # switched off at run time: joint states carry vibration only again
    res = set_remote_parameters(ros_node, f'{ns}/gearbox_sim', {'mean_rotation': False})
    assert res == [(True, '')], res
    n = len(subs['js'])
    assert wait_for(lambda: len(subs['js']) > n + 5, 20)
    assert np.abs(np.array(subs['js'].snapshot()[-1][1].position)).max() < 1e-3


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_clean_shutdown(node_process, ros_node, sig):
    from std_msgs.msg import Float64MultiArray
    proc, ns = start_gearbox(node_process, real_time_factor=0.0, block_size=500,
                             publish_clock=False)
    vib = Collector(ros_node, Float64MultiArray, f'{ns}/gearbox/vibration')
    assert wait_for(lambda: len(vib) > 5, 60), proc.output()
    code = proc.stop(sig, timeout_s=20)
    log = open(proc.log_path).read()  # stop() closed the log
    assert code == 0, log
    assert 'Traceback' not in log and 'ERROR' not in log, log


def test_impossible_start_value_exits_with_reason(tmp_path):
    res = subprocess.run([executable('gearbox_sim'), '--ros-args', '-p', 'sample_rate_hz:=500.0'],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode != 0
    assert 'too low' in res.stderr and 'Traceback' not in res.stderr, res.stderr


def test_launch_file_arguments_are_node_parameters():
    """The launch file's defaults are the table's, and launch_ros reads them back as the
    node's default values (YAML)."""
    import ast
    import os

    import yaml
    from gearbox_sim.node_params import TABLE
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'launch', 'gearbox_sim.launch.py')
    tree = ast.parse(open(path).read())   # launch_ros is not in the wheels: read it as text
    names = next(ast.literal_eval(n.value) for n in ast.walk(tree)
                 if isinstance(n, ast.Assign) and getattr(n.targets[0], 'id', '') == 'ARGUMENTS')
    assert 'TABLE.launch_default(name)' in open(path).read()
    for name in names:
        assert yaml.safe_load(TABLE.launch_default(name)) == TABLE[name].default, name


def test_one_modal_analysis_per_atomic_change_of_several_parameters(rclpy_context,
                                                                   monkeypatch):
    """A set_parameters_atomically call changing rate, stiffness, wave, noise, backlash
    and torque is one typed configuration, checked and applied with one modal analysis
    (the ground truth published after it reuses it); a refused one changes nothing."""
    from rclpy.parameter import Parameter
    from gearbox_sim import simulator
    from gearbox_sim.node import GearboxSimNode
    node = GearboxSimNode(cli_args=['--ros-args', '-r', f'__ns:=/count_{uuid.uuid4().hex[:8]}',
                                    '-p', 'publish_clock:=false', '-p', 'block_size:=500'])
    try:
        node.autostart()
        calls = []
        real = simulator.modal_analysis

        def counted(*args, **kwargs):
            calls.append(args)
            return real(*args, **kwargs)
        monkeypatch.setattr(simulator, 'modal_analysis', counted)
        change = {'sample_rate_hz': 6000.0, 'mesh_stiffness_factor': 0.9,
                  'mesh_stiffness_variation': 0.05, 'noise_rel': 0.01,
                  'backlash_enabled': True, 'mean_torque_nm': 80.0}
        result = node.set_parameters_atomically(
            [Parameter(k, value=v) for k, v in change.items()])
        assert result.successful, result.reason
        assert len(calls) == 1
        cfg = node._sim.config
        assert (cfg.sample_rate_hz, cfg.stiffness_factor, cfg.noise_rel) == (6000.0, 0.9, 0.01)
        assert cfg.backlash_enabled and cfg.mesh_stiffness_variation == 0.05
        assert node._loop.period_s == 500 / 6000.0
        calls.clear()
        result = node.set_parameters_atomically([Parameter('sample_rate_hz', value=500.0),
                                                 Parameter('noise_rel', value=0.5),
                                                 Parameter('mesh_stiffness_factor', value=0.8)])
        assert not result.successful and 'too low' in result.reason
        assert len(calls) == 1
        assert node._sim.config == cfg and node.params['noise_rel'] == 0.01
    finally:
        node.close()
        node.destroy_node()
