"""gearbox_sim's parameter table (plain data, no ROS import; see cm_base.params).

Model defaults are GearboxParams' (the paper's Table 1); stream defaults are
SimulatorConfig's and the crack's faults.Crack's. The ranges only catch typos: the
core's checks give the physical reasons (zero inertia, sample rate below the modes, ...).
``node_config`` maps the values onto the node's typed configuration.
"""
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cm_base.params import AUTOSTART, LOCK_PARAMS, Param, ParameterTable, dataclass_defaults
from gearbox_sim.config import SimulatorConfig
from gearbox_sim.faults import CRACK_GEARS, MESH_WAVES, Crack
from gearbox_sim.model import GearboxParams

_M = dataclass_defaults(GearboxParams)
_S = dataclass_defaults(SimulatorConfig)
_C = dataclass_defaults(Crack)


def _model(name, unit, lo, hi, text, apply='live', choices=()):
    return Param(name, _M[name], text, unit, None if lo is None else (lo, hi), choices,
                 apply=apply)


PARAMS = [
    AUTOSTART,
    _model('n_planets', '', 2, 12, 'number of planets N (channels planet_1..planet_N)',
           apply='fixed'),
    Param('sample_rate_hz', float(_S['sample_rate_hz']),
          'samples per second; refused if below 4x the highest natural frequency', 'Hz',
          (100.0, 200000.0), apply='live'),
    Param('block_size', 100, 'samples per gearbox/vibration message', '', (1, 100000),
          apply='live'),
    Param('real_time_factor', 1.0, 'sim seconds per wall second; 0 = as fast as possible', '',
          (0.0, 10000.0), apply='live', guarded=False),
    Param('pause_at_s', -1.0, 'hold the stream at the first block boundary at or after this sim '
          'time until it is raised (places scenario events exactly); -1 = never, 0 = before the '
          'first block', 's', (-1.0, 1e9), apply='live', guarded=False),
    Param('publish_clock', True, 'publish /clock after every block'),
    Param('seed', int(_S['seed']), 'seed of torque fluctuation and sensor noise', '',
          (0, 2 ** 31 - 1)),
    Param('epoch_s', 0.0, 'ROS time of sim time 0 (s since 1970); 0 = wall time at start. '
          'Simulators given the same epoch share one time base', 's', (0.0, 1e10)),
    Param('mesh_stiffness_factor', float(_S['stiffness_factor']),
          'uniform mesh-stiffness factor (paper Table 2: 0.8 = cracked)', '', (0.0, 10.0),
          apply='live'),
    Param('mesh_factors', None, 'per-mesh stiffness factors, 2N values in the order '
          'sun_planet_1..N, ring_planet_1..N, multiplying mesh_stiffness_factor', '',
          apply='live', type='double_array',
          shown_default='[1.0, ..] (2N values)'),
    Param('mesh_stiffness_variation', float(_S['mesh_stiffness_variation']),
          'healthy mesh-stiffness variation at the mesh frequency: k(1 + a*w), w of '
          'peak-to-peak 2 and mean 0 (0 = constant stiffness as in the paper)', '', (0.0, 0.99),
          apply='live'),
    Param('mesh_wave', _S['mesh_wave'], "shape w: 'rectangular' (single/double tooth contact, "
          "smoothed edges) or 'cosine' (fundamental only); a localized crack's window takes it "
          'too', '', choices=MESH_WAVES, apply='live'),
    Param('contact_ratio', float(_S['contact_ratio']), 'contact ratio epsilon: double contact '
          'for epsilon-1 of a mesh period; a crack acts over epsilon mesh periods', '',
          (1.1, 1.9), apply='live'),
    Param('crack_mesh', '', "mesh where the cracked tooth engages, e.g. 'sun_planet_1'; "
          "'' = no crack", apply='live'),
    Param('crack_depth', float(_C['depth']),
          'relative stiffness loss while the cracked tooth is in contact, at onset', '',
          (0.0, 1.0), apply='live'),
    Param('crack_onset_s', 0.0, 'sim time the crack appears; growth counts from it', 's',
          (0.0, 1e9), apply='live'),
    Param('crack_growth_per_s', float(_C['growth_per_s']), 'increase of the depth per sim '
          'second', '1/s', (0.0, 10.0), apply='live'),
    Param('crack_localized', bool(_C['localized']), 'true: loss only while the tooth is in '
          'contact (sidebands); false: whole mesh weakened', apply='live'),
    Param('crack_gear', _C['gear'], "gear carrying the cracked tooth: 'planet' (its sun and "
          "ring mesh, half a turn apart), 'sun' or 'ring' (every mesh of that gear in turn)", '',
          choices=CRACK_GEARS, apply='live'),
    Param('backlash_enabled', bool(_S['backlash_enabled']),
          'backlash nonlinearity on every mesh (eq 24)', apply='live'),
    Param('backlash_mm', float(_S['backlash_mm']), 'backlash b; paper: 0.1', 'mm', (0.0, 10.0),
          apply='live'),
    Param('noise_rel', float(_S['noise_rel']),
          "sensor noise SD relative to each channel's SD over the block", '', (0.0, 10.0),
          apply='live'),
    Param('mean_torque_nm', float(_S['mean_torque_nm']),
          'mean drive torque on the sun, balanced by the load on the carrier', 'N*m',
          (-1e6, 1e6), apply='live'),
    Param('torque_psd_nm2_per_hz', float(_S['torque_psd_nm2_per_hz']),
          'one-sided PSD of the broadband sun-torque fluctuation in its band (0.16 = 20 N*m '
          'rms per sample at 5 kHz); the same level at every sample rate', 'N^2*m^2/Hz',
          (0.0, 1e6), apply='live'),
    Param('torque_band_low_hz', float(_S['torque_band_hz'][0]),
          'low edge of the torque-fluctuation band', 'Hz', (0.0, 1e5), apply='live'),
    Param('torque_band_high_hz', float(_S['torque_band_hz'][1]),
          'high edge of the torque-fluctuation band; 0 = up to sample_rate_hz/2, a higher '
          'value is cut there', 'Hz', (0.0, 1e5), apply='live'),
    Param('input_speed_rpm', float(_S['input_speed_rpm']),
          'sun speed; sets the mesh frequency that times a localized crack and the mesh wave, '
          'and the steady rotation of mean_rotation', 'rpm', (0.0, 1e5), apply='live'),
    Param('mean_rotation', False, 'true: gearbox/joint_states include the steady rotation '
          '(sun at input_speed_rpm, the others along the rigid-body mode) with the vibration on '
          'top; false: vibration only. gearbox/vibration is vibration only either way',
          apply='live'),
    _model('sun_radius_mm', 'mm', 0.0, 1e4, 'sun pitch radius r_s'),
    _model('planet_radius_mm', 'mm', 0.0, 1e4, 'planet pitch radius r_p'),
    _model('carrier_radius_mm', 'mm', 0.0, 1e4, 'carrier radius r_k = r_c'),
    _model('pressure_angle_deg', 'deg', 0.0, 89.0, 'pressure angle alpha'),
    _model('mesh_stiffness', '', 0.0, 1e7,
           'mesh stiffness k of every mesh (paper unit: 100 = "10^8")'),
    _model('sun_inertia', 'kg*m^2', 0.0, 1e4, 'sun inertia J_s'),
    _model('planet_inertia', 'kg*m^2', 0.0, 1e4, 'planet inertia J_p'),
    _model('carrier_inertia', 'kg*m^2', 0.0, 1e4, 'carrier inertia J_c'),
    _model('planet_mass', 'kg', 0.0, 1e4, 'planet mass m_p, adds N*m_p*r_c^2 to the carrier'),
    _model('damping_model', '', None, None,
           "'modal' (gamma for every mode) or 'mesh' (literal eq 13)", choices=('modal', 'mesh')),
    _model('modal_damping_per_s', '1/s', 0.0, 1e5, 'modal decay rate gamma'),
    _model('mesh_damping', '', 0.0, 1e7, "mesh damping c_d of eq 13 (damping_model 'mesh')"),
    _model('sun_teeth', '', 1, 1000, 'sun teeth Z_s'),
    _model('planet_teeth', '', 1, 1000, 'planet teeth Z_p'),
    _model('ring_teeth', '', 1, 1000, 'ring teeth Z_r (mesh frequency f_m = Z_r f_c)'),
    _model('radii', '', None, None,
           "mesh lever arms: 'paper' (eq 14: pitch radii, r_c*cos(alpha) at the carrier; "
           "sun/carrier ratio 4.153) or 'base' (base radii r*cos(alpha) everywhere, Lin & "
           "Parker; ratio 2 r_c/r_s = 4.568)", choices=('paper', 'base')),
    *LOCK_PARAMS,
]
MODEL = [p.name for p in PARAMS if p.name in _M]
assert set(MODEL) == set(_M), 'gearbox_sim table out of date with GearboxParams'


@dataclass(frozen=True)
class GearboxNodeConfig:
    """What gearbox_sim runs with: the simulator's configuration and the node's stream.

    Parameters
    ----------
    simulator : the simulator's settings (model, rate, faults, noise, torque).
    block_size : samples per published block.
    real_time_factor : sim seconds per wall second (0 = as fast as possible).
    pause_at_s : sim time (s) to hold the stream at (-1 = never).
    publish_clock : whether /clock follows every block.
    epoch_s : ROS time (s since 1970) of sim time 0 (0 = wall time at start).
    mean_rotation : whether joint_states include the steady rotation.
    """

    simulator: SimulatorConfig
    block_size: int
    real_time_factor: float
    pause_at_s: float
    publish_clock: bool
    epoch_s: float
    mean_rotation: bool

    @property
    def block_period_s(self) -> float:
        """Sim seconds one block covers."""
        return self.block_size / self.simulator.sample_rate_hz


def node_config(values: Mapping[str, Any]) -> GearboxNodeConfig:
    """The typed configuration gearbox_sim's parameter values give (ValueError naming the
    field: the core's reason)."""
    return GearboxNodeConfig(
        simulator=SimulatorConfig.from_parameters(values),
        block_size=int(values['block_size']),
        real_time_factor=float(values['real_time_factor']),
        pause_at_s=float(values['pause_at_s']), publish_clock=bool(values['publish_clock']),
        epoch_s=float(values['epoch_s']), mean_rotation=bool(values['mean_rotation']))

TABLE = ParameterTable(
    'gearbox_sim', PARAMS, config=node_config,
    summary='Streams the planetary gearbox (`gearbox/vibration`, `gearbox/joint_states`, '
            '`gearbox/true_modes`, `/clock`).')
