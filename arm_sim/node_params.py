"""arm_sim's parameter table (plain data, no ROS import; see cm_base.params).

Defaults are the core's (ArmParams, ArmConfig, Trajectory); an unset per-joint list
takes the per-link defaults of arm_sim.model for ``n_links`` joints. The ranges only
catch typos: ArmConfig and ArmSimulator.check give the physical reasons.
``node_config`` maps the values onto the node's typed configuration.
"""
# mypy: disallow-untyped-calls=False
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from arm_sim.model import ArmParams
from arm_sim.simulator import LINK_DEFAULTS, ArmConfig
from arm_sim.trajectory import Trajectory
from cm_base.params import AUTOSTART, LOCK_PARAMS, Param, ParameterTable, dataclass_defaults

_A = dataclass_defaults(ArmParams)
_C = dataclass_defaults(ArmConfig)
_T = dataclass_defaults(Trajectory)


def _per_joint(name: str, unit: str, text: str) -> Param:
    """A live list of one value per joint; unset = the per-link defaults."""
    shown = ', '.join(f'{v:g}' for v in LINK_DEFAULTS[name])
    return Param(name, None, text, unit, apply='live', type='double_array',
                 shown_default=f'[{shown}][:n_links]')


PARAMS = [
    AUTOSTART,
    Param('n_links', 2, 'links (= flexible joints joint_1..joint_n, motors)', '', (2, 3),
          apply='fixed'),
    Param('sample_rate_hz', float(_C['sample_rate_hz']), 'samples per second of joint_states; '
          'refused below 4x the highest mode at the poses', 'Hz', (100.0, 20000.0),
          apply='live'),
    Param('block_size', 100, 'samples computed per step (joint_states messages sent together)',
          '', (1, 10000), apply='live'),
    Param('real_time_factor', 1.0, 'sim seconds per wall second; 0 = as fast as possible', '',
          (0.0, 10000.0), apply='live', guarded=False),
    Param('pause_at_s', -1.0, 'hold the stream at the first block boundary at or after this '
          'sim time until it is raised; -1 = never', 's', (-1.0, 1e9), apply='live',
          guarded=False),
    Param('publish_clock', True, 'publish /clock after every block'),
    Param('seed', int(_C['seed']), 'seed of the motor-torque and sensor noise', '',
          (0, 2 ** 31 - 1)),
    Param('epoch_s', 0.0, 'ROS time of sim time 0 (s since 1970); 0 = wall time at start', 's',
          (0.0, 1e10)),
    _per_joint('joint_stiffness_factor', '', 'stiffness factor of each joint: 0.8 = a 20 % '
               'stiffness loss (the fault)'),
    Param('poses_rad', None, 'the poses visited in turn, n_links joint angles each, one '
          'after the other; unset = all joints at 0', 'rad', apply='live', type='double_array',
          shown_default='[0, ..] (one pose)'),
    Param('dwell_s', float(_T['dwell_s']), 'time at rest at each pose', 's', (0.01, 1e6),
          apply='live'),
    Param('move_s', float(_T['move_s']), 'time of each move (quintic blend)', 's',
          (0.01, 1e6), apply='live'),
    Param('torque_noise_psd_nm2_per_hz', float(_C['torque_noise_psd_nm2_per_hz']),
          'one-sided PSD of the white motor-torque noise on each joint (broadband '
          'excitation of the modes)', 'N^2*m^2/Hz', (0.0, 1e6), apply='live'),
    Param('position_noise_rad', float(_C['position_noise_rad']),
          'sensor noise SD on the published positions', 'rad', (0.0, 1.0), apply='live'),
    _per_joint('link_lengths_m', 'm', 'link lengths (uniform rods)'),
    _per_joint('link_masses_kg', 'kg', 'link masses'),
    _per_joint('joint_stiffness_nm_per_rad', 'N*m/rad', 'healthy joint stiffness K'),
    _per_joint('joint_damping_nms_per_rad', 'N*m*s/rad', 'joint damping D'),
    _per_joint('motor_inertia_kgm2', 'kg*m^2', 'motor inertia B reflected to the joint'),
    Param('servo_bandwidth_hz', float(_A['servo_bandwidth_hz']),
          "each motor's PD servo on its own inertia: K_p = B w^2 with w = 2 pi this", 'Hz',
          (0.01, 1000.0), apply='live'),
    Param('servo_damping_ratio', float(_A['servo_damping_ratio']),
          "that servo's damping ratio: K_d = 2 zeta B w", '', (0.01, 10.0), apply='live'),
    *LOCK_PARAMS,
]


@dataclass(frozen=True)
class ArmNodeConfig:
    """What arm_sim runs with: the simulator's configuration and the node's stream.

    Parameters
    ----------
    simulator : the simulator's settings (arm, trajectory, rate, noise).
    block_size : samples per step.
    real_time_factor : sim seconds per wall second (0 = as fast as possible).
    pause_at_s : sim time (s) to hold the stream at (-1 = never).
    publish_clock : whether /clock follows every block.
    epoch_s : ROS time (s since 1970) of sim time 0 (0 = wall time at start).
    """

    simulator: ArmConfig
    block_size: int
    real_time_factor: float
    pause_at_s: float
    publish_clock: bool
    epoch_s: float

    @property
    def block_period_s(self) -> float:
        """Sim seconds one block covers."""
        return self.block_size / self.simulator.sample_rate_hz


def node_config(values: Mapping[str, Any]) -> ArmNodeConfig:
    """The typed configuration arm_sim's parameter values give (ValueError naming the
    field: the core's reason)."""
    return ArmNodeConfig(
        simulator=ArmConfig.from_parameters(dict(values)),
        block_size=int(values['block_size']),
        real_time_factor=float(values['real_time_factor']),
        pause_at_s=float(values['pause_at_s']), publish_clock=bool(values['publish_clock']),
        epoch_s=float(values['epoch_s']))


TABLE = ParameterTable(
    'arm_sim', PARAMS, config=node_config,
    summary='Streams a flexible-joint planar arm moving between poses (`joint_states`, '
            '`arm/true_modes`, `/clock`).')
