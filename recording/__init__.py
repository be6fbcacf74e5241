"""Recording and replay in rosbag2's MCAP format without rosbag2 (ARCHITECTURE §8).

Core (no node): :mod:`recording.bag` (BagWriter, SplitBagWriter, BagReader),
:mod:`recording.typesupport` (schemas, type hashes), :mod:`recording.qos` (the QoS
YAML of a bag). Nodes: ``recorder`` (:mod:`recording.recorder_node`), ``player``
(:mod:`recording.player_node`), with rosbag2's QoS rules on rclpy profiles in
:mod:`recording.ros_qos`. CLI: ``cm_sim bag info|export``.
"""
from recording.bag import (BagError, BagInfo, BagMessage, BagReader, BagWriter,  # noqa: F401
                           NotABagError, Recovery, SplitBagWriter, TopicInfo)
