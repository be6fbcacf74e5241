"""The compactor simulator as the application sees it (cm_base.plugins; setup.py names it)."""
from cm_base.plugins import SIMULATOR, NodePlugin, Topic
from compactor_sim.node_params import TABLE
from compactor_sim.run_summary import STATE_TOPIC, compactor_lines, compactors

PLUGIN = NodePlugin(
    executable='compactor_sim', node_class='compactor_sim.node:CompactorNode', table=TABLE,
    role=SIMULATOR, clock=True, order=30,
    commands=('compactor_sim.cli',),   # compactor
    offers=(Topic(STATE_TOPIC, table=True, awaited=True),),
    summary_key='compactors', summary_rows=compactors, summary_lines=compactor_lines,
    report='compactor_sim.report_panels:REPORT')   # density map, compaction over time
