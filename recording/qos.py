"""QoS profiles as rosbag2 (Jazzy, metadata version 9) stores them (no ROS import).

``offered_qos_profiles`` is a YAML list with one entry per publisher:
policy names as strings (``keep_last``, ``reliable``, ``transient_local``,
``automatic`` ...; older bags used the enum integers) and durations as
``{sec, nsec}`` (rosbag2_storage/src/rosbag2_storage/qos.cpp). Profiles are read by
attribute (an rclpy QoSProfile, or anything shaped like one); turning the YAML back
into rclpy profiles, and rosbag2's QoS choices, are on the node side:
``recording/ros_qos.py``.
"""
from collections.abc import Sequence
from typing import Any

import yaml

INFINITE_NS = 2 ** 63 - 1  # RMW_DURATION_INFINITE


def _time_dict(duration: Any) -> dict[str, int]:
    ns = int(duration.nanoseconds) if duration is not None else 0
    return {'sec': ns // 10 ** 9, 'nsec': ns % 10 ** 9}


def profile_to_dict(qos: Any) -> dict[str, Any]:
    """Write one rclpy QoSProfile (or anything shaped like one) as rosbag2's v9 mapping."""
    return {
        'history': qos.history.name.lower(),
        'depth': int(qos.depth),
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
        'deadline': _time_dict(qos.deadline),
        'lifespan': _time_dict(qos.lifespan),
        'liveliness': qos.liveliness.name.lower(),
        'liveliness_lease_duration': _time_dict(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def profiles_to_yaml(profiles: Sequence[Any]) -> str:
    """Write the ``offered_qos_profiles`` channel-metadata string for a list of QoSProfiles."""
    if not profiles:
        return ''
    return yaml.safe_dump([profile_to_dict(p) for p in profiles], sort_keys=False,
                          default_flow_style=False)
