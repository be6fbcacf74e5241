"""The arm's stream: configuration, stepping in blocks, and the true modes at the pose (no ROS).

``ArmConfig`` holds every setting and checks each field in ``__post_init__`` (naming
it); ``ArmSimulator.check`` adds the one check that needs modal analyses (the sample
rate against the highest mode over the trajectory's poses). A change is
``dataclasses.replace(config, ...)`` and one ``reconfigure``: the state carries over,
and a changed trajectory starts from where the reference stands with one move to its
first pose.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from arm_sim import integrator
from arm_sim.model import (DEFAULT_JOINT_DAMPING_NMS_PER_RAD, DEFAULT_JOINT_STIFFNESS_NM_PER_RAD,
                           DEFAULT_LINK_LENGTHS_M, DEFAULT_LINK_MASSES_KG,
                           DEFAULT_MOTOR_INERTIA_KGM2, N_LINKS, ZERO_OK, ArmParams,
                           Modes, chain_coefficients, checked_float, modal_analysis,
                           per_joint)
from arm_sim.trajectory import Trajectory
from cm_base.arrays import FloatArray

MIN_SAMPLES_PER_PERIOD = 4.0   # the sample rate is refused below this x the highest mode
# per-link defaults of ArmParams by field (a 2-link arm takes the first two)
LINK_DEFAULTS = {'link_lengths_m': DEFAULT_LINK_LENGTHS_M,
                 'link_masses_kg': DEFAULT_LINK_MASSES_KG,
                 'joint_stiffness_nm_per_rad': DEFAULT_JOINT_STIFFNESS_NM_PER_RAD,
                 'joint_damping_nms_per_rad': DEFAULT_JOINT_DAMPING_NMS_PER_RAD,
                 'motor_inertia_kgm2': DEFAULT_MOTOR_INERTIA_KGM2,
                 'joint_stiffness_factor': (1.0, 1.0, 1.0)}


@dataclass(frozen=True)
class ArmConfig:
    """Settings of the arm simulator (units in the names).

    Parameters
    ----------
    params : the arm's physics.
    trajectory : the poses it visits (n_links angles each).
    sample_rate_hz : output sample rate (Hz).
    seed : seed of the torque and sensor noise; fixed once built.
    torque_noise_psd_nm2_per_hz : one-sided PSD of the white motor-torque noise on each
        joint (N²·m²/Hz), the broadband excitation of the modes.
    position_noise_rad : SD of the sensor noise on the published angles (rad).
    max_omega_h : RK4 accuracy: the highest mode's ω times the step at most this.
    """

    params: ArmParams = field(default_factory=ArmParams)
    trajectory: Trajectory = field(default_factory=Trajectory)
    sample_rate_hz: float = 1000.0
    seed: int = 0
    torque_noise_psd_nm2_per_hz: float = 0.1
    position_noise_rad: float = 0.0
    max_omega_h: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.params, ArmParams) or not isinstance(self.trajectory, Trajectory):
            raise ValueError('params must be an ArmParams and trajectory a Trajectory')
        if self.trajectory.n_joints != self.params.n_links:
            raise ValueError(f'poses_rad: each pose needs {self.params.n_links} joint angles, '
                             f'got {self.trajectory.n_joints}')
        for name, zero_ok in (('sample_rate_hz', False), ('torque_noise_psd_nm2_per_hz', True),
                              ('position_noise_rad', True), ('max_omega_h', False)):
            object.__setattr__(self, name, checked_float(name, getattr(self, name), zero_ok))
        object.__setattr__(self, 'seed', int(self.seed))

    @classmethod
    def from_parameters(cls, values: dict[str, object]) -> ArmConfig:
        """The configuration arm_sim's node parameters give (names as in ``arm_sim
        --help``); a missing name keeps the default, an empty per-joint list takes the
        per-link defaults for ``n_links`` joints, an empty ``poses_rad`` one pose at 0."""
        n = int(values.get('n_links', 2))    # type: ignore[call-overload]
        if n not in N_LINKS:
            raise ValueError(f'n_links must be 2 or 3, got {n}')
        arm: dict[str, object] = {
            name: per_joint(name, values.get(name) or defaults[:n], n, name in ZERO_OK)
            for name, defaults in LINK_DEFAULTS.items()}
        for name in ('servo_bandwidth_hz', 'servo_damping_ratio'):
            if name in values:
                arm[name] = values[name]
        dflt = Trajectory()
        trajectory = Trajectory.from_flat(values.get('poses_rad') or [0.0] * n, n,
                                          values.get('dwell_s', dflt.dwell_s),  # type: ignore
                                          values.get('move_s', dflt.move_s))    # type: ignore
        kw = {name: values[name] for name in ('sample_rate_hz', 'seed',
                                              'torque_noise_psd_nm2_per_hz',
                                              'position_noise_rad') if name in values}
        return cls(ArmParams(**arm), trajectory, **kw)  # type: ignore[arg-type]


@dataclass(frozen=True)
class Block:
    """One block of samples, each of shape (samples,) or (samples, n).

    Parameters
    ----------
    time_s : sim time of each sample (s).
    position_rad : link angles q, with the sensor noise (rad).
    velocity_rad_s : link rates q' (rad/s).
    effort_nm : motor torques τ_m (eq 6), noise included (N·m).
    """

    time_s: FloatArray
    position_rad: FloatArray
    velocity_rad_s: FloatArray
    effort_nm: FloatArray


class ArmSimulator:
    """The flexible-joint arm streamed at a fixed sample rate (sim time starts at 0)."""

    def __init__(self, config: ArmConfig | None = None) -> None:
        config = ArmConfig() if config is None else config
        self._config: ArmConfig | None = None
        self.check(config)
        seeds = np.random.SeedSequence(config.seed).spawn(2)
        self._rng_torque = np.random.default_rng(seeds[0])
        self._rng_sensor = np.random.default_rng(seeds[1])
        self._k = 0.0            # samples since sim time 0 (fractional after a rate change)
        self._t0_s = 0.0         # sim time the trajectory's own time starts at
        self._from_rad: FloatArray | None = None   # a move's start before it, or None
        pose = np.asarray(config.trajectory.poses_rad[0])
        self._x = np.concatenate([pose, pose, np.zeros(2 * pose.size)])
        self._take(config)

    @property
    def config(self) -> ArmConfig:
        """The configuration in effect."""
        assert self._config is not None
        return self._config

    @property
    def sample_rate_hz(self) -> float:
        """Output sample rate (Hz)."""
        return self.config.sample_rate_hz

    @property
    def sim_time_s(self) -> float:
        """Sim time of the next sample (s)."""
        return self._k / self.config.sample_rate_hz

    @property
    def joint_names(self) -> list[str]:
        """joint_1 .. joint_n."""
        return [f'joint_{i + 1}' for i in range(self.config.params.n_links)]

    def check(self, config: ArmConfig) -> None:
        """Raise ValueError if ``config`` cannot be simulated here: another seed or number
        of links than this simulator's, or a sample rate below MIN_SAMPLES_PER_PERIOD x
        the highest mode at any of the trajectory's poses."""
        old = self._config
        if old is not None and config.seed != old.seed:
            raise ValueError('seed is fixed once the simulator is built')
        if old is not None and config.params.n_links != old.params.n_links:
            raise ValueError('n_links is fixed once the simulator is built')
        top_hz = self._highest_mode_hz(config)
        if config.sample_rate_hz < MIN_SAMPLES_PER_PERIOD * top_hz:
            raise ValueError(f'sample_rate_hz {config.sample_rate_hz:g} is below '
                             f'{MIN_SAMPLES_PER_PERIOD:g} x the highest mode '
                             f'({top_hz:.1f} Hz at the trajectory\'s poses)')

    @staticmethod
    def _highest_mode_hz(config: ArmConfig) -> float:
        return max(float(modal_analysis(config.params, np.asarray(p)).freq_hz[-1])
                   for p in config.trajectory.poses_rad)

    def reconfigure(self, config: ArmConfig) -> None:
        """Simulate with ``config`` from the next sample on (ValueError: refused, nothing
        changed). The state carries over; a new trajectory begins with one move from the
        reference's present pose to its first pose."""
        self.check(config)
        old = self.config
        t = self.sim_time_s
        if config.trajectory != old.trajectory:
            self._from_rad = self.reference(np.array([t]))[0][0]
            self._t0_s = t
        if config.sample_rate_hz != old.sample_rate_hz:
            self._k = t * config.sample_rate_hz
        self._take(config)

    def _take(self, config: ArmConfig) -> None:
        """Hold ``config`` (checked) and what the stepping reads from it."""
        self._config = config
        p = config.params
        self._a = chain_coefficients(p)
        self._stiffness = p.effective_stiffness()
        self._kp, self._kd = p.servo_gains()
        h = 1.0 / config.sample_rate_hz
        omega_top = 2 * math.pi * self._highest_mode_hz(config) * 1.2   # poses between
        self._substeps = max(1, math.ceil(omega_top * h / config.max_omega_h))
        self._h = h / self._substeps

    def reference(self, t_s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The servo's reference angle, rate and acceleration at sim times ``t_s`` (s)."""
        traj = self.config.trajectory
        t = np.asarray(t_s, dtype=float) - self._t0_s
        if self._from_rad is None:
            return traj.reference(t)
        first = Trajectory((tuple(self._from_rad), traj.poses_rad[0]), 1.0, traj.move_s)
        moving = t < traj.move_s
        out = traj.reference(t - traj.move_s)
        lead = first.reference(t[moving] + first.dwell_s)   # the blend of the move to pose 1
        for part, value in zip(out, lead):
            part[moving] = value
        return out

    def step(self, n: int) -> Block:
        """The next ``n`` samples (sim time advances by n / sample_rate_hz)."""
        cfg, p = self.config, self.config.params
        t = np.arange(n, dtype=float)
        t = (t + self._k) / cfg.sample_rate_hz
        qr, qrd, qrdd = self.reference(t)
        b = np.asarray(p.motor_inertia_kgm2)
        sd = math.sqrt(cfg.torque_noise_psd_nm2_per_hz * cfg.sample_rate_hz / 2)  # 0..fs/2
        tau = integrator.feed_forward(self._a, b, qr, qrd, qrdd) + \
            self._rng_torque.normal(0.0, 1.0, qr.shape) * sd
        q, qd, effort = integrator.rk4_block(
            self._x, self._a, self._stiffness, np.asarray(p.joint_damping_nms_per_rad), b,
            self._kp, self._kd, qr, qrd, tau, self._h, self._substeps)
        if cfg.position_noise_rad > 0:
            q = q + self._rng_sensor.normal(0.0, cfg.position_noise_rad, q.shape)
        self._k += n
        if self._from_rad is not None and self.sim_time_s - self._t0_s >= cfg.trajectory.move_s:
            self._t0_s += cfg.trajectory.move_s    # the lead-in move is over
            self._from_rad = None
        return Block(t, q, qd, effort)

    @property
    def pose_rad(self) -> FloatArray:
        """The link angles q now (rad), a copy."""
        return self._x[:self.config.params.n_links].copy()

    def true_modes(self) -> Modes:
        """The modes of model eq 7 at the present link angles."""
        return modal_analysis(self.config.params, self.pose_rad)

