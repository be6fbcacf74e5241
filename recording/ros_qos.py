"""rosbag2's QoS rules for the recorder and the player, on rclpy profiles (node side).

Reading a bag's ``offered_qos_profiles`` back into rclpy QoSProfiles, the
subscription QoS the recorder asks for, and the publisher QoS the player offers
(as rosbag2 does). The YAML text itself is ``recording/qos.py`` (no ROS import).
"""
import yaml
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                       ReliabilityPolicy)

from recording.qos import INFINITE_NS, profile_to_dict, profiles_to_yaml  # noqa: F401

# "Infinity" as some Foxy-era middlewares wrote it into bags; read as infinite.
_LEGACY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF),
                    (INFINITE_NS // 10 ** 9, INFINITE_NS % 10 ** 9)}

_POLICIES = (('history', HistoryPolicy), ('reliability', ReliabilityPolicy),
             ('durability', DurabilityPolicy), ('liveliness', LivelinessPolicy))


def _policy(enum, value):
    if isinstance(value, int):
        return enum(value)
    return enum[str(value).upper()]


def _duration(d):
    sec, nsec = int(d.get('sec', 0)), int(d.get('nsec', 0))
    if (sec, nsec) in _LEGACY_INFINITE:
        return None  # leave the rclpy default (infinite / unspecified)
    return Duration(seconds=sec, nanoseconds=nsec)


def yaml_to_profiles(text):
    """Parse ``offered_qos_profiles`` (string or already-loaded list) into QoSProfiles.

    Raises ValueError with a one-line reason on malformed text.
    """
    if not text:
        return []
    try:
        items = yaml.safe_load(text) if isinstance(text, str) else text
    except yaml.YAMLError as exc:
        raise ValueError(f'offered_qos_profiles is not YAML: {exc}') from None
    if not isinstance(items, list):
        raise ValueError('offered_qos_profiles is not a list')
    out = []
    for item in items:
        try:
            qos = QoSProfile(depth=int(item.get('depth', 10)) or 10)
            for key, enum in _POLICIES:
                if key in item:
                    setattr(qos, key, _policy(enum, item[key]))
            for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
                if isinstance(item.get(key), dict):
                    d = _duration(item[key])
                    if d is not None:
                        setattr(qos, key, d)
            qos.avoid_ros_namespace_conventions = bool(
                item.get('avoid_ros_namespace_conventions', False))
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            raise ValueError(f'bad QoS entry {item!r}: {exc}') from None
        out.append(qos)
    return out


def request_for_offers(offered, depth=1000):
    """Subscription QoS that connects to every publisher offering ``offered``.

    As rosbag2's recorder does: reliable only if every publisher is reliable,
    transient-local only if every one is (so latched messages are received),
    otherwise best-effort / volatile, which match anything. History depth does
    not affect compatibility; a deep queue keeps up with bursts.
    """
    qos = QoSProfile(depth=depth)
    offered = list(offered)
    all_reliable = bool(offered) and all(
        p.reliability == ReliabilityPolicy.RELIABLE for p in offered)
    all_latched = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
    qos.reliability = ReliabilityPolicy.RELIABLE if all_reliable or not offered \
        else ReliabilityPolicy.BEST_EFFORT
    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL if all_latched \
        else DurabilityPolicy.VOLATILE
    return qos


def offer_for_recorded(profiles, depth=None):
    """Publisher QoS for replaying a topic recorded with ``profiles`` (rosbag2's rule):
    the recorded profile if all publishers agreed on the compatibility-relevant
    policies, else the default (reliable, volatile, keep-last 10)."""
    if not profiles:
        return QoSProfile(depth=depth or 10)
    first = profiles[0]
    key = (lambda p: (p.reliability, p.durability, p.liveliness,
                      p.deadline.nanoseconds, p.liveliness_lease_duration.nanoseconds))
    if any(key(p) != key(first) for p in profiles[1:]):
        return QoSProfile(depth=depth or 10)
    qos = QoSProfile(depth=depth or max(int(first.depth), 10))
    qos.reliability, qos.durability = first.reliability, first.durability
    qos.liveliness = first.liveliness
    for attr in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        setattr(qos, attr, getattr(first, attr))
    return qos
