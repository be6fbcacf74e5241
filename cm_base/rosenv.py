"""Environment set-up the ROS 2 PyPI wheels leave to the user.

Done once per process before rclpy.init (docs/ARCHITECTURE.md, "Environment").
"""
import os
import sys

DDS_PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'fastdds_profiles.xml')
# node_host's: the same with synchronous publication (see the file)
DDS_PROFILE_HOST = os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                'fastdds_profiles_host.xml')
# any of these means the user configures Fast DDS themselves
_USER_DDS_CONFIG = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE',
                    'RMW_FASTRTPS_USE_QOS_FROM_XML')


def prepare_ros_environment(dds_profile: str = DDS_PROFILE) -> None:
    """Do everything a process of this package needs before ``rclpy.init``."""
    ensure_ament_prefix_path()
    ensure_dds_profile(dds_profile)


def ensure_dds_profile(profile: str = DDS_PROFILE) -> bool:
    """Load the package's Fast DDS profile (freed per-sample buffers) unless the user has one.

    rmw_fastrtps applies an XML history memory policy only with
    RMW_FASTRTPS_USE_QOS_FROM_XML=1; QoS set in code (depth, reliability, ...)
    still wins over the XML. Returns whether the profile was put in place.
    """
    # one of the package's own profiles (inherited from a parent, e.g. the runner) is not
    # the user's: a node_host child still gets its own
    ours = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE') in (DDS_PROFILE, DDS_PROFILE_HOST)
    if not ours and any(k in os.environ for k in _USER_DDS_CONFIG):
        return False
    os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = profile
    os.environ['RMW_FASTRTPS_USE_QOS_FROM_XML'] = '1'
    return True


def ensure_ament_prefix_path() -> list[str]:
    """Put this environment's prefix (and the package's install prefix) on AMENT_PREFIX_PATH.

    The wheels install a full ROS prefix into the virtual environment but do not
    set AMENT_PREFIX_PATH, which ament_index (message definitions, type hashes)
    reads at call time. Idempotent; keeps whatever the user already set first.

    Returns
    -------
    list of str
        AMENT_PREFIX_PATH's entries, as set.
    """
    here = os.path.dirname(os.path.abspath(__file__))
    candidates = [sys.prefix]
    # colcon install: <prefix>/lib/pythonX.Y/site-packages/condition_monitoring_sim
    parts = here.split(os.sep)
    if 'lib' in parts:
        prefix = os.sep.join(parts[:len(parts) - 1 - parts[::-1].index('lib')])
        if os.path.isdir(os.path.join(prefix, 'share', 'condition_monitoring_sim')):
            candidates.append(prefix)
    current = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for p in candidates:
        if p not in current and os.path.isdir(os.path.join(p, 'share')):
            current.append(p)
    os.environ['AMENT_PREFIX_PATH'] = os.pathsep.join(current)
    return current
