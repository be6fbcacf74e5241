"""The diagnostics node's parameter table (plain data, no ROS import).

Analysis defaults are MonitorConfig's; a setting MonitorConfig derives from the
stream (None there) is 0 here, "derived" (settings.derive_settings). ``monitor_config``
maps the values onto MonitorConfig at the stream's rate.
"""
from collections.abc import Mapping
from typing import Any, Optional

from cm_base.params import (AUTOSTART, LOCK_PARAMS, Param, ParameterError, ParameterTable,
                            dataclass_defaults)
from diagnostics.estimators import AUTO, method_names, needs_input
from diagnostics.monitor import MonitorConfig, nyquist_reasons

FIELDS = ('position', 'velocity', 'effort')
_D = dataclass_defaults(MonitorConfig)
WINDOW_DEFAULT_S = _D['window_s']   # window_s at this value (and no band): chosen by the survey


def _cfg(name, text, unit, lo, hi, apply='configure'):
    """A MonitorConfig setting; None there (derived from the stream) is 0 here."""
    default = _D[name]
    if default is None:
        default = 0 if isinstance(lo, int) else 0.0
    return Param(name, default, text, unit, (lo, hi), apply=apply)


PARAMS = [
    AUTOSTART,
    Param('input_type', 'vibration',
          'vibration (labelled Float64MultiArray blocks) or joint_state (sensor_msgs/JointState)',
          choices=('vibration', 'joint_state')),
    Param('time_channel', 'time', 'column with the sample times'),
    Param('input_channel', 'input_torque',
          "measured input column(s), comma-separated (multi-input FRF, LSCF); '' = "
          'output-only (SSI-cov)'),
    Param('response_channels', None, 'response columns; unset = every column but time and input',
          type='string_array'),
    Param('joint_names', None, 'JointState joints used as responses (input_type joint_state)',
          type='string_array'),
    Param('joint_field', 'position', 'JointState field of the responses', choices=FIELDS),
    Param('input_joint', '', "JointState joint(s) whose input_field is a measured input, "
          "comma-separated; '' = none"),
    Param('input_field', 'effort', 'JointState field of input_joint', choices=FIELDS),
    Param('sample_rate_hz', 0.0, "the stream's sample rate; 0 = learnt from the stream. Given, "
          'a band or baseline_hz above its Nyquist frequency is refused, and a stream at '
          'another rate is WARN', 'Hz', (0.0, 1e6)),
    _cfg('window_s', 'analysis window (of data); at its default, with the band derived, '
         'lengthened once the survey finds a mode below the band (at most '
         f"{_D['window_max_s']:g} s)", 's', 1.0, 600.0),
    _cfg('fast_window_s', 'short window that catches step changes; 0 = derived', 's', 0.0, 60.0),
    _cfg('hop_s', 'time between analyses (of data, rounded to segments); 0 = derived', 's',
         0.0, 60.0),
    _cfg('nperseg', 'Welch segment length (even, >= 64); 0 = derived from the stream', 'samples',
         0, 1 << 20),
    _cfg('overlap', 'Welch segment overlap', 'fraction', 0.0, 0.95),
    Param('band_min_hz', 0.0, 'lowest analysed frequency; 0 (with band_max_hz 0) = derived',
          'Hz', (0.0, 1e6)),
    Param('band_max_hz', 0.0, 'highest analysed frequency; 0 = derived (0.4 x sample rate)',
          'Hz', (0.0, 1e6)),
    Param('method', _D['method'],
          'auto (frf with an input channel, else ssi), frf (LSCF) or ssi (SSI-cov)',
          choices=(AUTO, *method_names())),
    _cfg('lscf_max_order', 'highest LSCF model order of the stabilisation diagram (>= 6); '
         '0 = derived', '', 0, 200),
    _cfg('ssi_max_order', 'highest SSI model order of the stabilisation diagram (>= 6); '
         '0 = derived', '', 0, 200),
    _cfg('ssi_block_rows', 'SSI-cov block rows (>= 4); 0 = derived', '', 0, 1000),
    _cfg('baseline_windows', 'windows the baseline is learnt from; 0 = derived', '', 0, 1000),
    _cfg('significance_alpha', 'per-window false-alarm probability of the shift significance '
         'test', '', 1e-9, 0.5),
    Param('baseline_hz', None, 'baseline frequencies from a model; unset = learn them', 'Hz',
          type='double_array'),
    Param('harmonic_orders_hz', None, 'known harmonic frequencies (shaft orders, mesh '
          'frequency): lines there are tested as harmonics at a looser threshold; unset = '
          'none known', 'Hz', type='double_array'),
    _cfg('change_percent', 'short-window deviation that restarts the long window', '%',
         0.1, 100.0),
    _cfg('steady_hops', 'while steady, fit the long window every this many hops (the short '
         'one at every hop); 1 = every hop', '', 1, 100),
    _cfg('hop_phase', 'hops of the stream left out at its start, its fraction '
         'after a gap: this node fits, learns and takes its steady long fits that much later; '
         'a fleet spreads its nodes, 0 alone', 'hops', 0.0, 100.0),
    _cfg('raise_windows', 'consecutive windows to raise a level', '', 1, 100),
    _cfg('clear_windows', 'consecutive windows to clear a level', '', 1, 100),
    _cfg('hysteresis', 'clear threshold as a fraction of the raise threshold', '', 0.05, 1.0),
    _cfg('warn_shift_percent', '|frequency shift| for WARN', '%', 0.01, 100.0, apply='live'),
    _cfg('error_shift_percent', '|frequency shift| for ERROR', '%', 0.02, 100.0, apply='live'),
    Param('hardware_id', '', "hardware_id of the status; '' = the node's namespace, or its name "
          'without one', apply='live'),
    Param('publish_period_s', 1.0, '/diagnostics period (wall clock)', 's', (0.05, 60.0)),
    Param('stale_timeout_s', 3.0, 'no input for this long (wall clock) = STALE', 's',
          (0.1, 3600.0), apply='live'),
    Param('queue_blocks', 2000, 'blocks buffered for the analysis thread', '', (10, 100000)),
    Param('max_block_values', 2_000_000, 'values (rows x columns) in one vibration block; a '
          'larger block is refused as bad input block_too_large (bounds the memory a '
          'message takes)', '', (1000, 1 << 40)),
    Param('queue_mb', 256.0, 'samples buffered for the analysis thread (beyond: blocks dropped)',
          'MB', (1.0, 65536.0)),
    Param('reset_baseline', False, 'true = forget the baseline and learn it again (as the '
          '~/reset_baseline service; with lock_detection, set it with unlock_token); reads back '
          'false', apply='live', command=True),
    *LOCK_PARAMS,
]


def check(v):
    """Combinations no single range catches (and the 'even' / 'at least' rules)."""
    if v['input_type'] == 'joint_state' and not v['joint_names']:
        raise ParameterError('input_type joint_state needs joint_names')
    try:    # MonitorConfig's own rules (the rate's are below, once it is known)
        monitor_config(v, v['sample_rate_hz'] or 1.0)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    given = v['input_joint' if v['input_type'] == 'joint_state' else 'input_channel'].strip(' ,')
    if needs_input(v['method']) and not given:
        raise ParameterError(f"method {v['method']!r} needs a measured input (input_channel, "
                             'or input_joint for joint_state)')
    if (v['band_min_hz'] or v['band_max_hz']) and not v['band_min_hz'] < v['band_max_hz']:
        raise ParameterError('band_min_hz must be below band_max_hz (or both 0 = derived)')
    if v['sample_rate_hz']:       # the rate known now: refuse what its Nyquist rules out
        why = nyquist_reasons(v['sample_rate_hz'], band_of(v), v['baseline_hz'])[1]
        if why:
            raise ParameterError(why)


def monitor_config(v: Mapping[str, Any], sample_rate_hz: float) -> MonitorConfig:
    """The monitor's configuration these parameter values give for a stream at
    ``sample_rate_hz`` (Hz): 0 = derived is None there, the band's high edge 0 is
    0.4 x the rate, and window_s left at its default with no band lets the survey
    lengthen the window."""
    def given(name: str) -> Any:          # 0 = derive it from the stream (derive_settings)
        return v[name] or None
    band = None
    if v['band_min_hz'] or v['band_max_hz']:
        band = (v['band_min_hz'], v['band_max_hz'] or 0.4 * sample_rate_hz)
    same = {name: v[name] for name in _SAME_NAME}
    derived = {name: given(name) for name in _GIVEN_OR_DERIVED}
    return MonitorConfig(
        sample_rate_hz=sample_rate_hz, band_hz=band,
        window_auto=band is None and v['window_s'] == WINDOW_DEFAULT_S,
        baseline_hz=list(v['baseline_hz']) if v['baseline_hz'] else None,
        harmonic_orders_hz=list(v['harmonic_orders_hz'] or []) or None, **same, **derived)


# parameters that are MonitorConfig fields of the same name: as they are, or 0 = None
_SAME_NAME = ('overlap', 'window_s', 'method', 'significance_alpha', 'warn_shift_percent',
              'error_shift_percent', 'raise_windows', 'clear_windows', 'hysteresis',
              'change_percent', 'steady_hops', 'hop_phase')
_GIVEN_OR_DERIVED = ('nperseg', 'fast_window_s', 'hop_s', 'lscf_max_order', 'ssi_max_order',
                     'ssi_block_rows', 'baseline_windows')


def band_of(v: Mapping[str, Any]) -> Optional[tuple]:
    """(band_min_hz, band_max_hz) as given, None when both are 0 (derived)."""
    return (v['band_min_hz'], v['band_max_hz']) if v['band_min_hz'] or v['band_max_hz'] \
        else None


TABLE = ParameterTable(
    'diagnostics', PARAMS, check=check,
    summary='Modal tracking and crack detection on `gearbox/vibration` or `joint_states`.')
