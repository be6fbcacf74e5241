"""Recording and replay in rosbag2's MCAP format without rosbag2 (ARCHITECTURE §8).

Core (no node), one concern per module: :mod:`recording.writer` (BagWriter, one
file), :mod:`recording.split_writer` (SplitBagWriter, a bag folder),
:mod:`recording.reader` (BagReader, a file or folder), :mod:`recording.mcap_file` (one
file read from its summary or by a scan), :mod:`recording.scan` (raw bytes: capped
decompression, salvage, Recovery), :mod:`recording.recovery` (``cm_sim bag recover``),
:mod:`recording.metadata` (rosbag2's metadata YAML and folder layout, the records
readers hand out), :mod:`recording.errors` (BagError and the per-chunk cap),
:mod:`recording.typesupport` (schemas, type hashes), :mod:`recording.qos` (the QoS
YAML of a bag). Nodes: ``recorder`` (:mod:`recording.recorder_node`), ``player``
(:mod:`recording.player_node`), with rosbag2's QoS rules on rclpy profiles in
:mod:`recording.ros_qos`. CLI: ``cm_sim bag info|export``.
"""
from recording.errors import BagError, NotABagError  # noqa: F401
from recording.metadata import BagInfo, BagMessage, TopicInfo  # noqa: F401
from recording.reader import BagReader  # noqa: F401
from recording.scan import Recovery  # noqa: F401
from recording.split_writer import SplitBagWriter  # noqa: F401
from recording.writer import BagWriter  # noqa: F401
