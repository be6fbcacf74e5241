"""The recorder's and the player's parameter tables (plain data, no ROS import).

Defaults are RecorderConfig's and PlayerConfig's (recording/config.py), onto which the
tables map the values. Everything is applied at configure: a change while unconfigured
is used by the next configure (a new bag, a new playback).
"""
from cm_base.params import AUTOSTART, Param, ParameterTable, dataclass_defaults
from recording.config import PlayerConfig, RecorderConfig
from recording.writer import COMPRESSIONS

_R = dataclass_defaults(RecorderConfig)
_P = dataclass_defaults(PlayerConfig)

RECORDER = ParameterTable('recorder', [
    AUTOSTART,
    Param('topics', None, 'topics to record; unset = all topics (new ones picked up by polling)',
          type='string_array'),
    Param('exclude', list(_R['exclude']), 'topics not recorded when recording all',
          type='string_array'),
    Param('output', _R['output'], "bag path; '' = bags/cm_sim_YYYYmmdd_HHMMSS.mcap"),
    Param('split_size_mb', _R['split_size_mb'], 'start a new file after this many MB (0 = '
          'off); with splitting, output is a rosbag2 bag folder', 'MB', (0.0, 1e6)),
    Param('split_duration_s', _R['split_duration_s'],
          'start a new file after this long (0 = off)', 's', (0.0, 1e7)),
    Param('poll_period_s', _R['poll_period_s'],
          'graph polling period for new topics (wall clock)', 's', (0.05, 60.0)),
    Param('flush_period_s', _R['flush_period_s'], 'longest time data stays in memory', 's',
          (0.05, 60.0)),
    Param('compression', _R['compression'], 'chunk compression', choices=COMPRESSIONS),
    Param('chunk_size_kb', _R['chunk_size_kb'], 'chunk size before it is closed early', 'kB',
          (16, 1 << 20)),
    Param('queue_depth', _R['queue_depth'], 'subscription history depth', 'messages',
          (1, 1 << 20)),
], config=RecorderConfig.from_parameters,
    summary='Records topics to a rosbag2-compatible MCAP bag (activate starts, deactivate '
            'pauses, cleanup finishes the file).')

PLAYER = ParameterTable('player', [
    AUTOSTART,
    Param('bag', _P['bag'], 'bag path: .mcap file or bag folder (or the positional BAG argument)'),
    Param('rate', _P['rate'], 'playback speed factor (1 = recorded timing)', '', (1e-3, 1e4)),
    Param('start_offset_s', _P['start_offset_s'], 'start this far into the bag', 's',
          (0.0, 1e9)),
    Param('loop', _P['loop'], 'play again from the start when done'),
    Param('topics', None, 'only these topics; unset = all', type='string_array'),
    Param('remap', None, "topic renames, each 'from=to' (or quoted 'from:=to'); ROS remapping "
          '(--ros-args -r from:=to) works too', type='string_array'),
    Param('clock_hz', _P['clock_hz'], '/clock publishing rate with the bag time (0 = off)',
          'Hz', (0.0, 1e4)),
    Param('delay_s', _P['delay_s'], 'wait before the first message so subscribers match', 's',
          (0.0, 3600.0)),
    Param('wait_subscribers_s', _P['wait_subscribers_s'], 'first wait up to this long until '
          "every played topic has a subscriber (0 = don't; delay_s still applies)", 's',
          (0.0, 3600.0)),
    Param('ack_timeout_s', _P['ack_timeout_s'], 'at the end, wait up to this long until '
          "reliable subscribers acknowledged everything (0 = don't)", 's', (0.0, 3600.0)),
    Param('queue_depth', _P['queue_depth'], 'publisher history depth at least (a reliable '
          'subscriber that falls behind catches up from it)', 'messages', (1, 1 << 20)),
], config=PlayerConfig.from_parameters,
    summary='Replays a rosbag2-compatible MCAP bag with its recorded timing and QoS.')
