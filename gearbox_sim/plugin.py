"""The gearbox simulator as the application sees it (cm_base.plugins; setup.py names it)."""
from cm_base.plugins import SIMULATOR, NodePlugin, Topic
from gearbox_sim.node_params import TABLE

PLUGIN = NodePlugin(
    executable='gearbox_sim', node_class='gearbox_sim.node:GearboxSimNode', table=TABLE,
    role=SIMULATOR, hostable=True, clock=True, order=10,
    commands=('gearbox_sim.cli',),   # modes
    # the diagnostics of its namespace and the recorders read the vibration before it streams
    offers=(Topic('gearbox/vibration', awaited=True),
            Topic('gearbox/true_modes', latched=True, table=True)))
