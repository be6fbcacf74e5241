"""The recorder's and the player's parameter tables (plain data, no ROS import).

Chunk defaults are BagWriter's. Everything is applied at configure: a change
while unconfigured is used by the next configure (a new bag, a new playback).
"""
import inspect

from cm_base.params import AUTOSTART, Param, ParameterTable
from recording.writer import BagWriter

_W = {k: v.default for k, v in inspect.signature(BagWriter).parameters.items()}
DEFAULT_EXCLUDE = ['/rosout', '/parameter_events']

RECORDER = ParameterTable('recorder', [
    AUTOSTART,
    Param('topics', None, 'topics to record; unset = all topics (new ones picked up by polling)',
          type='string_array'),
    Param('exclude', list(DEFAULT_EXCLUDE), 'topics not recorded when recording all',
          type='string_array'),
    Param('output', '', "bag path; '' = bags/cm_sim_YYYYmmdd_HHMMSS.mcap"),
    Param('split_size_mb', 0.0, 'start a new file after this many MB (0 = off); with splitting, '
          'output is a rosbag2 bag folder', 'MB', (0.0, 1e6)),
    Param('split_duration_s', 0.0, 'start a new file after this long (0 = off)', 's',
          (0.0, 1e7)),
    Param('poll_period_s', 1.0, 'graph polling period for new topics (wall clock)', 's',
          (0.05, 60.0)),
    Param('flush_period_s', 1.0, 'longest time data stays in memory', 's', (0.05, 60.0)),
    Param('compression', _W['compression'], 'chunk compression', choices=('zstd', 'lz4', 'none')),
    Param('chunk_size_kb', _W['chunk_size'] // 1024, 'chunk size before it is closed early', 'kB',
          (16, 1 << 20)),
    Param('queue_depth', 1000, 'subscription history depth', 'messages', (1, 1 << 20)),
], summary='Records topics to a rosbag2-compatible MCAP bag (activate starts, deactivate '
           'pauses, cleanup finishes the file).')

PLAYER = ParameterTable('player', [
    AUTOSTART,
    Param('bag', '', 'bag path: .mcap file or bag folder (or the positional BAG argument)'),
    Param('rate', 1.0, 'playback speed factor (1 = recorded timing)', '', (1e-3, 1e4)),
    Param('start_offset_s', 0.0, 'start this far into the bag', 's', (0.0, 1e9)),
    Param('loop', False, 'play again from the start when done'),
    Param('topics', None, 'only these topics; unset = all', type='string_array'),
    Param('remap', None, "topic renames, each 'from=to' (or quoted 'from:=to'); ROS remapping "
          '(--ros-args -r from:=to) works too', type='string_array'),
    Param('clock_hz', 0.0, '/clock publishing rate with the bag time (0 = off)', 'Hz',
          (0.0, 1e4)),
    Param('delay_s', 1.0, 'wait before the first message so subscribers match', 's',
          (0.0, 3600.0)),
    Param('wait_subscribers_s', 0.0, 'first wait up to this long until every played topic has a '
          "subscriber (0 = don't; delay_s still applies)", 's', (0.0, 3600.0)),
    Param('ack_timeout_s', 3.0, 'at the end, wait up to this long until reliable subscribers '
          "acknowledged everything (0 = don't)", 's', (0.0, 3600.0)),
    Param('queue_depth', 100, 'publisher history depth at least (a reliable subscriber that '
          'falls behind catches up from it)', 'messages', (1, 1 << 20)),
], summary='Replays a rosbag2-compatible MCAP bag with its recorded timing and QoS.')
