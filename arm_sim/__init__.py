"""arm_sim: a flexible-joint planar robot arm and its ROS 2 node.

The core (model, trajectory, simulator) imports no ROS; node, node_params and plugin
are the thin ROS side. It stands on cm_base only and knows no other simulator.
"""
