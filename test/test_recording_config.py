"""The recorder's and the player's typed configurations (recording/config.py), no ROS: the
tables' defaults are the configs' defaults, the tables map their values onto them, and a
bad field is refused with its name, on construction and on a replace."""
import dataclasses

import pytest

from recording.config import PlayerConfig, RecorderConfig
from recording.node_params import PLAYER, RECORDER
from recording.writer import BagWriter


def _unset_arrays(table):
    """The table's defaults as a node declares them: an unset array reads back empty."""
    return {k: [] if v is None else v for k, v in table.defaults().items()}


def test_the_tables_defaults_are_the_configs_defaults():
    assert RECORDER.config(RECORDER.defaults()) == RecorderConfig()
    assert RECORDER.config(_unset_arrays(RECORDER)) == RecorderConfig()
    assert PLAYER.config(PLAYER.defaults()) == PlayerConfig()
    assert PLAYER.config(_unset_arrays(PLAYER)) == PlayerConfig()
    # the writer a default recorder opens is the writer's own default
    writer = BagWriter.__init__.__defaults__
    assert (RecorderConfig().chunk_size_bytes, RecorderConfig().compression) == writer


def test_the_recorder_table_maps_onto_its_config():
    cfg = RECORDER.config(RECORDER.defaults() | {
        'topics': ['gearbox/vibration', '/diagnostics'], 'exclude': [], 'output': 'a.mcap',
        'split_size_mb': 2.5, 'split_duration_s': 60.0, 'chunk_size_kb': 64,
        'compression': 'lz4'})
    assert cfg.topics == ('gearbox/vibration', '/diagnostics') and cfg.exclude == ()
    assert (cfg.split_size_bytes, cfg.split_duration_ns) == (2_500_000, 60_000_000_000)
    assert (cfg.chunk_size_bytes, cfg.compression, cfg.output) == (65536, 'lz4', 'a.mcap')
    assert RECORDER.config(RECORDER.defaults() | {'topics': []}).topics is None   # all


def test_the_player_table_parses_its_remaps():
    cfg = PLAYER.config(PLAYER.defaults() | {'remap': ['/a=/b', ' /c := /d '], 'rate': 2,
                                             'topics': ['/a']})
    assert cfg.remap == (('/a', '/b'), ('/c', '/d')) and cfg.remaps == {'/a': '/b', '/c': '/d'}
    assert cfg.rate == 2.0 and isinstance(cfg.rate, float) and cfg.topics == ('/a',)
    with pytest.raises(ValueError, match="remap entry '/a' is not 'from:=to' or 'from=to'"):
        PLAYER.config(PLAYER.defaults() | {'remap': ['/a']})


@pytest.mark.parametrize('cls,change,words', [
    (RecorderConfig, {'compression': 'gzip'}, 'compression must be one of zstd, lz4, none'),
    (RecorderConfig, {'flush_period_s': 0.0}, 'flush_period_s must be > 0'),
    (RecorderConfig, {'split_size_mb': -1.0}, 'split_size_mb must be >= 0'),
    (RecorderConfig, {'queue_depth': 2.5}, 'queue_depth must be a whole number'),
    (RecorderConfig, {'poll_period_s': float('nan')}, 'poll_period_s must be a finite number'),
    (RecorderConfig, {'topics': ('',)}, 'topics must be topic names'),
    (PlayerConfig, {'rate': 0.0}, 'rate must be > 0'),
    (PlayerConfig, {'delay_s': -0.5}, 'delay_s must be >= 0'),
    (PlayerConfig, {'loop': 'yes', 'clock_hz': True}, 'clock_hz must be a finite number'),
    (PlayerConfig, {'remap': (('/a',),)}, 'remap must be'),
])
def test_a_bad_field_is_named(cls, change, words):
    with pytest.raises(ValueError, match=words):
        cls(**change)
    with pytest.raises(ValueError, match=words):      # a replace is checked again
        dataclasses.replace(cls(), **change)


def test_the_configs_are_frozen_and_normalised():
    cfg = RecorderConfig(exclude=['/rosout'], queue_depth=10.0, split_size_mb=1)
    assert cfg.exclude == ('/rosout',) and cfg.queue_depth == 10 and \
        isinstance(cfg.queue_depth, int) and isinstance(cfg.split_size_mb, float)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.output = 'b.mcap'
    assert dataclasses.replace(PlayerConfig(), bag='x.mcap').bag == 'x.mcap'


def test_a_live_node_refuses_a_bad_field_when_it_is_set(rclpy_context):
    """On real nodes (unconfigured, so 'configure' parameters may change): a change is
    one typed configuration, built and checked when set; refused with the field's
    reason (the values stay), accepted as the node's config."""
    from rclpy.parameter import Parameter

    from recording.player_node import Player
    from recording.recorder_node import Recorder
    player, recorder = Player(), Recorder()
    try:
        (res,) = player.set_parameters([Parameter('remap', value=['/a'])])
        assert not res.successful and "remap entry '/a'" in res.reason, res.reason
        assert player.params.config().remap == ()
        res = player.set_parameters_atomically([Parameter('remap', value=['/a=/b']),
                                                Parameter('rate', value=4.0)])
        assert res.successful, res.reason
        assert player.params.config().remaps == {'/a': '/b'} and \
            player.params.config().rate == 4.0
        (res,) = recorder.set_parameters([Parameter('exclude', value=['/rosout', ''])])
        assert not res.successful and 'exclude must be topic names' in res.reason, res.reason
        (res,) = recorder.set_parameters([Parameter('split_size_mb', value=2.0)])
        assert res.successful and recorder.params.config().split_size_bytes == 2_000_000
    finally:
        for node in (player, recorder):
            node.destroy_node()
