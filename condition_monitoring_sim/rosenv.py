"""Environment set-up the ROS 2 PyPI wheels leave to the user (DESIGN §3)."""
import os
import sys


def ensure_ament_prefix_path():
    """Put this Python environment's prefix (and this package's install prefix) on AMENT_PREFIX_PATH.

    The wheels install a full ROS prefix into the virtual environment but do not
    set AMENT_PREFIX_PATH, which ament_index (message definitions, type hashes)
    reads at call time. Idempotent; keeps whatever the user already set first.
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
