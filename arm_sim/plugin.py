"""The arm simulator as the application sees it (cm_base.plugins; setup.py names it)."""
from arm_sim.node_params import TABLE
from cm_base.plugins import SIMULATOR, NodePlugin, Topic

PLUGIN = NodePlugin(
    executable='arm_sim', node_class='arm_sim.node:ArmSimNode', table=TABLE,
    role=SIMULATOR, hostable=True, clock=True, order=40,
    # the recorders read the joint states before it streams
    offers=(Topic('joint_states', awaited=True),
            Topic('arm/true_modes', latched=True, table=True)))
