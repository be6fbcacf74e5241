"""arm_sim as a real process over real DDS (local only, a domain of the session: conftest):
JointState at the set rate, the true modes at the pose through a pose change, a live joint
stiffness loss, a refused value, and the diagnostics node tracking the arm's modes from its JointState.

The streams run in real time, so the file is in the real-time group (conftest)."""
import subprocess
import time
import uuid

import numpy as np
import pytest
from conftest import executable, wait_for
from hardening_support import StatusWatcher, mode_values
from test_gearbox_node import Collector, latched

from arm_sim.model import ArmParams, joint_modes, modal_analysis
from cm_base.messages import msg_to_scalars, time_to_seconds
from cm_base.remote import set_remote_parameters

pytestmark = pytest.mark.xdist_group('real_time')

START = [0.0, 0.2]   # nearly stretched out
POSE = [0.3, 1.6]
JOINTS = ['joint_1', 'joint_2']


def start_arm(node_process, **params):
    """arm_sim in a namespace of its own, /clock remapped into it."""
    ns = f'/arm{uuid.uuid4().hex[:10]}'
    proc = node_process('arm_sim', params=params,
                        ros_args=['-r', f'__ns:={ns}', '-r', f'/clock:={ns}/clock'])
    return proc, ns


def true_modes_collector(ros_node, ns):
    from std_msgs.msg import Float64MultiArray
    return Collector(ros_node, Float64MultiArray, f'{ns}/arm/true_modes', latched())


def test_help_lists_topics_and_parameters():
    res = subprocess.run([executable('arm_sim'), '--help'], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stderr
    for word in ('joint_states', 'arm/true_modes', '/clock', 'joint_stiffness_factor',
                 'poses_rad', 'sample_rate_hz', 'block_size', 'torque_noise_psd_nm2_per_hz'):
        assert word in res.stdout, word


@pytest.mark.parametrize('params, words', [
    ({'joint_stiffness_nm_per_rad': [1e4]}, 'joint_stiffness_nm_per_rad needs 2 values'),
    ({'sample_rate_hz': 150.0}, 'sample_rate_hz 150 is below 4 x the highest mode'),
    ({'n_links': 5}, 'n_links out of range'),
])
def test_an_impossible_start_value_exits_2_with_one_line(params, words):
    args = [f'{k}:={v}' for k, v in params.items()]
    cmd = [executable('arm_sim'), '--ros-args'] + [x for a in args for x in ('-p', a)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    errors = [line for line in res.stderr.splitlines() if 'arm_sim: error' in line]
    assert len(errors) == 1 and words in errors[0], res.stderr


def test_joint_states_at_the_set_rate_a_pose_change_then_a_stiffness_loss(node_process,
                                                                          ros_node):
    from sensor_msgs.msg import JointState
    fs = 500.0
    proc, ns = start_arm(node_process, sample_rate_hz=fs, block_size=50, poses_rad=START,
                         move_s=1.0, real_time_factor=1.0, position_noise_rad=1e-5)
    js = Collector(ros_node, JointState, f'{ns}/joint_states', 2000)
    modes = true_modes_collector(ros_node, ns)
    assert wait_for(lambda: len(js) > 0 and len(modes) > 0, 60), proc.output()
    time.sleep(0.5)
    n0, t0 = len(js), time.monotonic()
    time.sleep(4.0)
    rate = (len(js) - n0) / (time.monotonic() - t0)
    assert abs(rate - fs) < 0.1 * fs, rate       # real time: the wall rate is the set rate
    msgs = [m for _, m in js.snapshot()]
    for m in msgs[-200:]:
        assert list(m.name) == JOINTS
        assert len(m.position) == len(m.velocity) == len(m.effort) == 2
        assert np.all(np.isfinite(np.r_[m.position, m.velocity, m.effort]))
    stamps = np.array([time_to_seconds(m.header.stamp) for m in msgs])
    # one continuous record: every step 1/fs (float64 at ~1.8e9 s resolves ~0.24 us)
    assert np.all(np.abs(np.diff(stamps) - 1 / fs) < 2e-6)
    pose = np.array([m.position for m in msgs[-500:]]).mean(0)
    np.testing.assert_allclose(pose, START, atol=0.05)

    def truth_at(target):
        """The latest arm/true_modes row once the pose is within 0.03 rad of ``target``;
        its modes are checked against the model at the pose it reports."""
        def near():
            rows = [msg_to_scalars(m) for _, m in modes.snapshot()]
            rows = [r for r in rows if max(abs(r['joint_1_rad'] - target[0]),
                                           abs(r['joint_2_rad'] - target[1])) < 0.03]
            return rows[-1] if rows else None
        row = wait_for(near, 20)
        assert row, msg_to_scalars(modes.snapshot()[-1][1])
        at = np.array([row['joint_1_rad'], row['joint_2_rad']])
        factors = (row['joint_1_stiffness_factor'], row['joint_2_stiffness_factor'])
        expected = modal_analysis(ArmParams(joint_stiffness_factor=factors), at)
        seen = np.array([row[f'mode_{i + 1}_hz'] for i in range(4)])
        np.testing.assert_allclose(seen, expected.freq_hz, rtol=1e-9)
        return row, expected

    first, _ = truth_at(START)
    # a pose change at run time: the arm moves (1 s) and its modes move with it
    assert set_remote_parameters(ros_node, f'{ns}/arm_sim', {'poses_rad': POSE}) == \
        [(True, '')]
    time.sleep(1.5)
    truth, expected = truth_at(POSE)
    assert truth['mode_4_hz'] < 0.8 * first['mode_4_hz'], (first, truth)
    mode = joint_modes(expected)[0]

    # a 20 % stiffness loss of joint 1 at run time: its mode falls by about sqrt(0.8)
    assert set_remote_parameters(ros_node, f'{ns}/arm_sim',
                                 {'joint_stiffness_factor': [0.8, 1.0]}) == [(True, '')]
    weak = wait_for(lambda: [msg_to_scalars(m) for _, m in modes.snapshot()
                             if msg_to_scalars(m)['joint_1_stiffness_factor'] == 0.8], 20)
    assert weak, modes.snapshot()[-1]
    ratio = weak[-1][f'mode_{mode + 1}_hz'] / truth[f'mode_{mode + 1}_hz']
    assert abs(ratio - np.sqrt(0.8)) < 0.02, ratio
    # an impossible value: refused with the reason, the stream goes on
    ok, why = set_remote_parameters(ros_node, f'{ns}/arm_sim',
                                    {'joint_stiffness_factor': [0.8, 0.0]})[0]
    assert not ok and 'joint_stiffness_factor must be > 0' in why, why
    n1 = len(js)
    assert wait_for(lambda: len(js) > n1 + 100, 10), proc.output()
    assert proc.alive() and proc.stop() == 0


def test_the_diagnostics_node_tracks_the_arms_modes_from_its_joint_states(node_process,
                                                                          ros_node):
    """The robot-stack use: diagnostics given input_type joint_state and the joint names,
    on the arm's joint_states at a fixed pose; output-only (SSI) on the link angles."""
    # 500 samples/s in bursts of 25: one JointState per sample is Python work on both
    # sides, and the machine is shared
    proc, ns = start_arm(node_process, sample_rate_hz=500.0, block_size=25,
                         poses_rad=POSE, real_time_factor=1.0)
    diag = node_process('diagnostics', params={
        # joint_1's angle alone: both joint modes show in it at comparable levels; in
        # joint_2's the lighter link's mode is ~25x the heavier one's, and the latter,
        # incoherent there (each motor has its own noise), is taken for hum on joint_1
        'input_type': 'joint_state', 'joint_names': JOINTS[:1], 'joint_field': 'position',
        'window_s': 20.0, 'baseline_windows': 2, 'band_min_hz': 10.0, 'band_max_hz': 80.0,
        'publish_period_s': 0.5},
        ros_args=['-r', f'__ns:={ns}'])
    watcher = StatusWatcher(ros_node, f'{ns[1:]}/diagnostics: modal tracking')
    expected = modal_analysis(ArmParams(), np.array(POSE))
    joint_hz = expected.freq_hz[joint_modes(expected)]

    def both_joint_modes(st):
        """A status after the baseline whose modes include each joint mode within 3 %
        (the pose wanders ~0.01 rad under the noise); a window may hold one of them."""
        seen = np.array(list(mode_values(st[2]).values()))
        return st[0] != 'STALE' and 'learning' not in st[1] and seen.size > 0 and \
            all(np.min(np.abs(seen / f - 1)) < 0.03 for f in joint_hz)
    try:
        st = watcher.wait(both_joint_modes, 150)
        assert st, (watcher.last(), joint_hz, diag.output()[-3000:])
    finally:
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-4000:])
    assert diag.alive() and proc.alive()


def test_arm_sim_is_a_lifecycle_node(node_process, ros_node):
    """autostart:=false: silent until configured and activated, paused by deactivate,
    gone at cleanup (test_node_lifecycle's walk, as every node takes it)."""
    from sensor_msgs.msg import JointState
    from test_node_lifecycle import Lifecycle, _walk, count_of
    proc, ns = start_arm(node_process, autostart=False, sample_rate_hz=500.0, block_size=50,
                         publish_clock=False)
    count = count_of(ros_node, JointState, f'{ns}/joint_states', 1000)
    lc = Lifecycle(ros_node, f'{ns}/arm_sim')
    try:
        _walk(lc, count, proc)
    finally:
        lc.close()
