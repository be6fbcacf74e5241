"""The diagnostics node as the application sees it (cm_base.plugins; setup.py names it)."""
from cm_base.plugins import CONSUMER, NodePlugin
from diagnostics.node_params import TABLE
from diagnostics.run_summary import machine_lines, machines

PLUGIN = NodePlugin(
    executable='diagnostics', node_class='diagnostics.node:DiagnosticsNode', table=TABLE,
    role=CONSUMER, hostable=True, order=20, watches=('gearbox/vibration',),
    commands=('diagnostics.cli', 'diagnostics.fleet_cli'),   # analyze, fleet-analyze
    summary_key='machines', summary_rows=machines, summary_lines=machine_lines,
    report='diagnostics.report_panels:REPORT')   # modal tracking, FRF, channel health
