"""cm_base: the pieces every package of condition_monitoring_sim builds on.

Parameter tables, status tasks, message conversion, the node base class and its
pacing, executors, the analysis worker, paths, errors and the ROS environment. It
imports nothing from the packages above it (gearbox_sim, compactor_sim, diagnostics,
recording, condition_monitoring_sim); the layer contract (.importlinter) checks that.
"""
