"""Planetary-gearbox torsional model (seed paper 1) and its streaming simulator.

- :mod:`gearbox_sim.model`: parameters, M, C, K, modes, FRF (eqs 7-20), no ROS.
- :mod:`gearbox_sim.faults`: backlash function (eq 24), tooth crack schedule.
- :mod:`gearbox_sim.integrators`: exact linear and exponential nonlinear integrators.
- :mod:`gearbox_sim.simulator`: ``GearboxSimulator`` producing sample blocks.
- :mod:`gearbox_sim.cli`: ``cm_sim modes``.
- :mod:`gearbox_sim.node`: the ROS 2 node (imports rclpy).
"""
