"""The recorder and the player as the application sees them (cm_base.plugins; setup.py
names them)."""
from cm_base.plugins import CONSUMER, RECORDER, NodePlugin, Topic
from recording.node_params import PLAYER, RECORDER as RECORDER_TABLE

RECORDER_PLUGIN = NodePlugin(
    executable='recorder', node_class='recording.recorder_node:Recorder',
    table=RECORDER_TABLE, role=RECORDER, order=40,
    commands=('recording.cli',))   # bag info / export / ...

# a replayed recording may hold the simulators' tables: the runner reads them from the
# player's namespace as it would from theirs (names only: recording knows no simulator)
PLAYER_PLUGIN = NodePlugin(
    executable='player', node_class='recording.player_node:Player', table=PLAYER,
    role=CONSUMER, order=50,
    offers=(Topic('gearbox/true_modes', latched=True, table=True),
            Topic('compactor/state', table=True)))
