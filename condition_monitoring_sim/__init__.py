"""condition_monitoring_sim: shared pieces of the package (CLI, message conversion, node helpers).

The numerical cores live in their own packages (gearbox_sim, diagnostics,
compactor_sim, recording) and import nothing from ROS.
"""
__version__ = '0.1.0'
