"""Diagnostics by modal tracking: FRF estimation, automatic modal identification,
mode tracking, a level detector with persistence and hysteresis (plain Python),
and the ``diagnostics`` ROS node that publishes them on /diagnostics."""
