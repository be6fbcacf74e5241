"""compactor_sim's parameter table (plain data, no ROS import).

Scene and machine defaults are RunConfig's; the controller's are CompactorRun's;
the fixed settings' ranges are Settings.LIMITS. ``node_config`` maps the values onto
the node's typed configuration.
"""
import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cm_base.params import (AUTOSTART, LOCK_PARAMS, Param, ParameterError, ParameterTable,
                            dataclass_defaults)
from compactor_sim.drum import AMPLITUDE_MIN_MM, Settings
from compactor_sim.runtime import CompactorRun, RunConfig

_R = dataclass_defaults(RunConfig)
_K = {k: v.default for k, v in inspect.signature(CompactorRun).parameters.items()}
_S = dataclass_defaults(Settings)
_LIM = Settings.LIMITS
# CompactorRun's own fixed setting when given none (its amplitude differs from Settings')
FIXED_AMPLITUDE_MM = 1.2


def _scene(name, field_name, text, unit, lo, hi):
    return Param(name, _R[field_name], text, unit, (lo, hi), group='scene')


PARAMS = [
    AUTOSTART,
    _scene('grid_nx', 'nx', 'cells along travel (0.2 m each)', '', 20, 400),
    _scene('grid_nz', 'nz', 'cells in depth (0.1 m each)', '', 6, 60),
    _scene('soft_zone_to_m', 'soft_zone_to_m', 'soft ground from the lane start to here', 'm',
           0.0, 80.0),
    _scene('wall_gap_m', 'wall_gap_m', 'drum turning point before the wall', 'm', 0.6, 10.0),
    _scene('fill_density_kg_m3', 'fill_rho_kg_m3', 'initial density of the fill', 'kg/m^3',
           1450.0, 1900.0),
    _scene('soft_density_kg_m3', 'soft_rho_kg_m3', 'initial density of the soft zone', 'kg/m^3',
           1450.0, 1900.0),
    _scene('drum_mass_kg', 'drum_mass_kg', 'vibrating drum mass', 'kg', 500.0, 20000.0),
    _scene('frame_mass_kg', 'frame_mass_kg', 'frame load on the drum', 'kg', 0.0, 20000.0),
    _scene('over_compaction_hold_s', 'over_compaction_hold_s',
           'over-compaction is reported while the ground crushed within this much sim time',
           's', 0.01, 600.0),
    Param('frequency_hz', _S['frequency_hz'], 'fixed-mode exciter frequency', 'Hz',
          _LIM['frequency_hz'], apply='live', group='settings'),
    Param('amplitude_mm', FIXED_AMPLITUDE_MM,
          f'fixed-mode nominal amplitude; 0 = off, else {AMPLITUDE_MIN_MM:g} or more', 'mm',
          _LIM['amplitude_mm'], apply='live', group='settings'),
    Param('speed_m_s', _S['speed_m_s'], 'fixed-mode travel speed', 'm/s', _LIM['speed_m_s'],
          apply='live', group='settings'),
    Param('smart_mode', bool(_K['smart']), 'smart compactor on (true) or fixed settings (false)',
          apply='live', group='controller'),
    Param('target_degree_of_compaction', _K['target'], 'target rho/rho_max under the track', '',
          (0.80, 0.98), apply='live', group='controller'),
    Param('wall_ppv_limit_mm_s', _K['ppv_limit_mm_s'], 'peak particle velocity limit at the wall',
          'mm/s', (1.0, 200.0), apply='live', group='controller'),
    Param('liftoff_limit', _K['liftoff_limit'], 'share of a window off the ground that counts '
          'as jumping', '', (0.05, 1.0), apply='live', group='controller'),
    Param('real_time_factor', 1.0, 'simulated / wall time; 0 = as fast as possible', '',
          (0.0, 1000.0), apply='live', group='pacing', guarded=False),
    Param('pause_at_s', -1.0, 'hold the simulation at this sim time until raised; -1 = never',
          's', (-1.0, 1e9), apply='live', group='pacing', guarded=False),
    Param('state_rate_hz', 10.0, 'compactor/state rate (sim time)', 'Hz', (0.5, 100.0),
          apply='live', group='rates', guarded=False),
    Param('density_rate_hz', 2.0, 'compactor/density rate (sim time)', 'Hz', (0.1, 50.0),
          apply='live', group='rates', guarded=False),
    Param('accel_block_s', 0.1, 'compactor/drum_acceleration block length (sim time)', 's',
          (0.01, 2.0), apply='live', group='rates', guarded=False),
    Param('diagnostics_rate_hz', 1.0, '/diagnostics rate (sim time)', 'Hz', (0.1, 10.0),
          apply='live', group='rates', guarded=False),
    Param('publish_clock', False, 'publish /clock (simulated time)', apply='fixed'),
    Param('epoch_s', 0.0, 'ROS time of sim time 0; 0 = wall time at start', 's', (0.0, 1e11),
          apply='fixed'),
    *LOCK_PARAMS,
]


def check(v):
    if v['wall_gap_m'] + 2.0 > v['grid_nx'] * 0.2:
        raise ParameterError('grid too short for the lane: raise grid_nx or lower wall_gap_m')
    try:
        Settings(v['frequency_hz'], v['amplitude_mm'], v['speed_m_s']).validate()
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


# CompactorRun.request keywords of the live settings and controller parameters
REQUEST = {'frequency_hz': 'frequency_hz', 'amplitude_mm': 'amplitude_mm',
           'speed_m_s': 'speed_m_s', 'smart_mode': 'smart',
           'target_degree_of_compaction': 'target', 'wall_ppv_limit_mm_s': 'ppv_limit_mm_s',
           'liftoff_limit': 'liftoff_limit'}


@dataclass(frozen=True)
class CompactorNodeConfig:
    """What compactor_sim runs with.

    Parameters
    ----------
    run : the scene and the machine (fixed for a run).
    requests : the live settings and controller targets as CompactorRun.request
        keywords (frequency_hz Hz, amplitude_mm mm, speed_m_s m/s, smart, target,
        ppv_limit_mm_s mm/s, liftoff_limit), sorted by keyword.
    real_time_factor : sim seconds per wall second (0 = as fast as possible).
    pause_at_s : sim time (s) to hold at (-1 = never).
    rates_hz : publication rates (sim time, Hz) of 'state', 'density', 'accel', 'diag'.
    publish_clock : whether /clock is published.
    epoch_s : ROS time (s) of sim time 0 (0 = wall time at start).
    """

    run: RunConfig
    requests: tuple
    real_time_factor: float
    pause_at_s: float
    rates_hz: tuple
    publish_clock: bool
    epoch_s: float

    def request(self) -> dict:
        """The CompactorRun.request keywords (a dict)."""
        return dict(self.requests)

    def changed_requests(self, old: 'CompactorNodeConfig') -> dict:
        """The request keywords whose values differ from ``old``'s."""
        before = old.request()
        return {k: v for k, v in self.requests if before.get(k) != v}


def node_config(v: Mapping[str, Any]) -> CompactorNodeConfig:
    """The typed configuration compactor_sim's parameter values give (ValueError: the
    core's reason)."""
    run = RunConfig(nx=v['grid_nx'], nz=v['grid_nz'], soft_zone_to_m=v['soft_zone_to_m'],
                    wall_gap_m=v['wall_gap_m'], fill_rho_kg_m3=v['fill_density_kg_m3'],
                    soft_rho_kg_m3=v['soft_density_kg_m3'], drum_mass_kg=v['drum_mass_kg'],
                    frame_mass_kg=v['frame_mass_kg'],
                    over_compaction_hold_s=v['over_compaction_hold_s'])
    rates = {'state': v['state_rate_hz'], 'density': v['density_rate_hz'],
             'accel': 1.0 / v['accel_block_s'], 'diag': v['diagnostics_rate_hz']}
    return CompactorNodeConfig(
        run=run, requests=tuple(sorted((k, v[name]) for name, k in REQUEST.items())),
        real_time_factor=float(v['real_time_factor']), pause_at_s=float(v['pause_at_s']),
        rates_hz=tuple(sorted(rates.items())), publish_clock=bool(v['publish_clock']),
        epoch_s=float(v['epoch_s']))


TABLE = ParameterTable(
    'compactor_sim', PARAMS, check=check, config=node_config,
    summary='A vibratory roller compacting a cellular ground next to a wall (`compactor/*`).')
