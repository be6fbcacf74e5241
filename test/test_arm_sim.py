"""arm_sim's core: the pose-dependent modes against an independent computation, the joint
stiffness factor, the trajectory, the stream against the modes, and bad settings refused."""
import dataclasses

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from arm_sim.model import ArmParams, joint_modes, modal_analysis
from arm_sim.simulator import ArmConfig, ArmSimulator
from arm_sim.trajectory import Trajectory

POSE_OUT = np.array([0.0, 0.0])      # arm stretched out
POSE_FOLDED = np.array([0.3, 1.6])   # elbow at 90 degrees


def independent_modes_hz(p: ArmParams, q: np.ndarray) -> np.ndarray:
    """Natural frequencies from first principles: M(q) = Σ m Jvᵀ Jv + I Jwᵀ Jw with the
    centre-of-mass Jacobians by central differences, stiffness by hand, scipy eigh."""
    n = len(q)
    length, mass = np.array(p.link_lengths_m), np.array(p.link_masses_kg)

    def centres(angles):
        phi = np.cumsum(angles)
        tips = np.cumsum(length[:, None] * np.c_[np.cos(phi), np.sin(phi)], axis=0)
        base = np.vstack([[0.0, 0.0], tips[:-1]])
        return base + 0.5 * length[:, None] * np.c_[np.cos(phi), np.sin(phi)]

    eps = 1e-6
    jac = np.stack([(centres(q + eps * e) - centres(q - eps * e)) / (2 * eps)
                    for e in np.eye(n)], axis=-1)          # (link, xy, joint)
    m_q = np.zeros((n, n))
    for i in range(n):
        jw = np.r_[np.ones(i + 1), np.zeros(n - i - 1)]
        m_q += mass[i] * jac[i].T @ jac[i] + mass[i] * length[i] ** 2 / 12 * np.outer(jw, jw)
    b = np.array(p.motor_inertia_kgm2)
    w_s = 2 * np.pi * p.servo_bandwidth_hz
    k = np.array(p.joint_stiffness_nm_per_rad) * np.array(p.joint_stiffness_factor)
    mass_x = scipy.linalg.block_diag(m_q, np.diag(b))
    stiff_x = np.block([[np.diag(k), -np.diag(k)], [-np.diag(k), np.diag(k + b * w_s ** 2)]])
    return np.sqrt(scipy.linalg.eigh(stiff_x, mass_x, eigvals_only=True)) / (2 * np.pi)


@pytest.mark.parametrize('params', [ArmParams(), ArmParams(
    link_lengths_m=(0.6, 0.5, 0.3), link_masses_kg=(10.0, 6.0, 2.0),
    joint_stiffness_nm_per_rad=(3e4, 1.2e4, 3e3), joint_damping_nms_per_rad=(3.0, 1.0, 0.3),
    motor_inertia_kgm2=(2.0, 0.6, 0.1), joint_stiffness_factor=(1.0, 0.7, 1.0))],
    ids=['2-link', '3-link'])
def test_modes_match_an_independent_computation_and_move_with_the_pose(params):
    n = params.n_links
    poses = [np.zeros(n), np.r_[0.3, 1.6, -1.2][:n]]
    found = [modal_analysis(params, q).freq_hz for q in poses]
    for q, f in zip(poses, found):
        np.testing.assert_allclose(f, independent_modes_hz(params, q), rtol=1e-6)
    # the highest joint mode moves by well over 10 % between the two poses
    top_change = abs(found[1][-1] / found[0][-1] - 1)
    assert top_change > 0.10, (found, top_change)


def test_a_weaker_joint_lowers_its_mode_by_about_the_root_of_the_factor():
    healthy = ArmParams()
    for joint in range(2):
        factors = [1.0, 1.0]
        factors[joint] = 0.8
        weak = dataclasses.replace(healthy, joint_stiffness_factor=tuple(factors))
        modes = modal_analysis(healthy, POSE_FOLDED)
        mode = joint_modes(modes)[joint]
        assert modes.joint_energy[joint, mode] > 0.9     # this joint's spring dominates it
        ratio = modal_analysis(weak, POSE_FOLDED).freq_hz[mode] / modes.freq_hz[mode]
        # a spring holding share E of the strain energy: ratio ~ sqrt(1 - 0.2 E), E > 0.9
        assert abs(ratio - np.sqrt(0.8)) < 0.015, (joint, ratio)
        others = [i for i in joint_modes(modes) if i != mode]
        assert all(modal_analysis(weak, POSE_FOLDED).freq_hz[i] >= 0.97 * modes.freq_hz[i]
                   for i in others)


def test_the_trajectory_dwells_moves_smoothly_and_loops():
    traj = Trajectory(((0.0, 0.0), (1.0, -0.5)), dwell_s=2.0, move_s=1.0)
    t = np.arange(0.0, 2 * traj.period_s, 1e-3)
    q, qd, qdd = traj.reference(t)
    np.testing.assert_allclose(q[t < 2.0], 0.0)
    np.testing.assert_allclose(q[(t > 3.0) & (t < 5.0)], [[1.0, -0.5]] * int(np.sum(
        (t > 3.0) & (t < 5.0))), atol=1e-12)
    np.testing.assert_allclose(q[np.searchsorted(t, traj.period_s + 1.0)], 0.0, atol=1e-9)
    # rate and acceleration are the derivatives of the angle (no steps anywhere)
    inner = slice(1, -1)    # np.gradient is one-sided at the ends
    np.testing.assert_allclose(np.gradient(q[:, 0], t)[inner], qd[inner, 0], atol=2e-3)
    np.testing.assert_allclose(np.gradient(qd[:, 0], t)[inner], qdd[inner, 0], atol=2e-2)
    assert np.max(np.abs(qd[:, 0])) == pytest.approx(1.875, rel=1e-3)    # 15/8 of 1 rad/s


def test_the_arm_follows_its_trajectory():
    traj = Trajectory(((0.0, 0.5), (0.8, 1.5)), dwell_s=3.0, move_s=1.5)
    sim = ArmSimulator(ArmConfig(trajectory=traj, torque_noise_psd_nm2_per_hz=0.0))
    block = sim.step(int(7.0 * sim.sample_rate_hz))     # a move and most of the next dwell
    at_end = block.position_rad[-1]
    np.testing.assert_allclose(at_end, [0.8, 1.5], atol=2e-3)
    ref = sim.reference(block.time_s)[0]
    assert np.max(np.abs(block.position_rad - ref)) < 0.02       # tracking error (rad)


def test_the_stream_rings_at_the_true_modes_of_its_pose():
    """Output-only: the link angles' spectrum at a fixed pose peaks at the joint modes."""
    cfg = ArmConfig(trajectory=Trajectory((tuple(POSE_FOLDED),)), seed=3)
    sim = ArmSimulator(cfg)
    q = sim.step(int(120 * sim.sample_rate_hz)).position_rad
    modes = sim.true_modes()
    freq, psd = scipy.signal.welch(q - q.mean(0), fs=sim.sample_rate_hz, nperseg=4096, axis=0)
    for joint, mode in enumerate(joint_modes(modes)):
        f_true = modes.freq_hz[mode]
        band = (freq > 0.7 * f_true) & (freq < 1.3 * f_true)
        f_peak = freq[band][np.argmax(psd[band, joint])]
        assert abs(f_peak / f_true - 1) < 0.03, (joint, f_peak, f_true)
    # the pose the modes are at is the commanded one: no drift with noise alone
    np.testing.assert_allclose(sim.pose_rad, POSE_FOLDED, atol=0.05)


def test_a_live_stiffness_change_keeps_time_and_state_and_moves_the_mode():
    sim = ArmSimulator(ArmConfig(trajectory=Trajectory((tuple(POSE_FOLDED),))))
    sim.step(500)
    before = sim.true_modes().freq_hz
    weak = dataclasses.replace(sim.config, params=dataclasses.replace(
        sim.config.params, joint_stiffness_factor=(0.8, 1.0)))
    sim.reconfigure(weak)
    block = sim.step(500)
    assert block.time_s[0] == pytest.approx(0.5)
    assert np.all(np.isfinite(block.position_rad))
    mode = joint_modes(modal_analysis(ArmParams(), sim.pose_rad))[0]
    assert sim.true_modes().freq_hz[mode] < 0.92 * before[mode]


def test_a_new_trajectory_starts_with_a_move_from_where_the_arm_is():
    sim = ArmSimulator(ArmConfig(trajectory=Trajectory(((0.0, 0.5),), move_s=1.0),
                                 torque_noise_psd_nm2_per_hz=0.0))
    sim.step(1000)
    sim.reconfigure(dataclasses.replace(sim.config, trajectory=Trajectory(
        ((0.5, 1.0), (0.0, 0.5)), dwell_s=2.0, move_s=1.0)))
    t = sim.sim_time_s + np.array([0.0, 0.5, 1.0, 2.5])
    q = sim.reference(t)[0]
    np.testing.assert_allclose(q[0], [0.0, 0.5], atol=1e-12)     # no jump
    np.testing.assert_allclose(q[1], [0.25, 0.75], atol=1e-12)   # half way (symmetric blend)
    np.testing.assert_allclose(q[2:], [[0.5, 1.0]] * 2, atol=1e-12)
    block = sim.step(3000)
    np.testing.assert_allclose(block.position_rad[-1], [0.5, 1.0], atol=2e-3)


@pytest.mark.parametrize('values, words', [
    ({'n_links': 4}, 'n_links must be 2 or 3, got 4'),
    ({'link_lengths_m': [0.5]}, 'link_lengths_m needs 2 values'),
    ({'joint_stiffness_nm_per_rad': [1e4, -1.0]}, 'joint_stiffness_nm_per_rad must be > 0'),
    ({'joint_stiffness_factor': [1.0, 0.0]}, 'joint_stiffness_factor must be > 0'),
    ({'poses_rad': [0.0, 0.5, 1.0]}, 'poses_rad needs a multiple of 2'),
    ({'dwell_s': 0.0}, 'dwell_s must be > 0'),
    ({'torque_noise_psd_nm2_per_hz': -1.0}, 'torque_noise_psd_nm2_per_hz must be >= 0'),
    ({'servo_bandwidth_hz': float('nan')}, 'servo_bandwidth_hz must be > 0'),
])
def test_bad_settings_are_refused_in_one_line_naming_them(values, words):
    with pytest.raises(ValueError, match=words) as info:
        ArmConfig.from_parameters(values)
    assert '\n' not in str(info.value)


def test_a_sample_rate_below_the_modes_is_refused_and_another_n_links_too():
    with pytest.raises(ValueError, match=r'sample_rate_hz 150 is below 4 x the highest mode'):
        ArmSimulator(ArmConfig.from_parameters({'sample_rate_hz': 150.0}))
    sim = ArmSimulator(ArmConfig.from_parameters({}))
    three = ArmConfig.from_parameters({'n_links': 3, 'poses_rad': [0.0, 0.5, 0.5]})
    with pytest.raises(ValueError, match='n_links is fixed'):
        sim.reconfigure(three)
    assert sim.config.params.n_links == 2
    assert ArmSimulator(three).joint_names == ['joint_1', 'joint_2', 'joint_3']


def test_the_core_table_and_plugin_import_no_rclpy():
    """The core, the parameter table and the plugin run without ROS (the node alone has it)."""
    import subprocess
    import sys
    code = ('import sys, arm_sim.simulator, arm_sim.node_params, arm_sim.plugin; '
            'print("rclpy" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == 'False', out.stdout + out.stderr


def test_the_robot_arm_scenario_parses_with_values_the_tables_accept():
    """arm_sim/scenarios/robot_arm.yaml (run by path: `cm_sim run arm_sim/scenarios/...`)."""
    import os
    from arm_sim.node_params import TABLE
    from condition_monitoring_sim.scenario import load_scenario
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'arm_sim', 'scenarios', 'robot_arm.yaml')
    sc = load_scenario(path)
    arm = sc.node('arm_sim')
    values = dict(TABLE.defaults(), **TABLE.typed(arm.params))
    TABLE.validate(values)
    cfg = TABLE.config(values).simulator
    (event,) = sc.events
    changed = TABLE.config(dict(values, **TABLE.typed(event.set))).simulator
    assert changed.params.joint_stiffness_factor == (0.8, 1.0)
    ArmSimulator(cfg).check(changed)
