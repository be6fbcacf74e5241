"""condition_monitoring_sim: the application on top of the other packages.

The ``cm_sim`` command line, every node's parameter table (tables), scenarios, the
bring-up and watcher (graph), node_host, the runner, summary and report. Below it:
gearbox_sim, compactor_sim, diagnostics and recording, all on cm_base.
"""
__version__ = '0.1.0'
