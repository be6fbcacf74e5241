"""The environment `./run` builds is exactly requirements.lock.

`pip freeze` of the running interpreter must list every distribution the lock
pins for this Python, at the locked version, and nothing else. The only
entries allowed beyond the lock are metadata folders that a locked wheel
ships inside itself (the ROS wheels carry `rclpy-7.1.5-py3.11.egg-info` and
the like for the Python packages they bundle): such an entry must appear in
the RECORD of a locked distribution, so it cannot come from anywhere else.
"""
import os
import subprocess
import sys
from importlib import metadata

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LOCK = os.path.join(ROOT, 'requirements.lock')
PROJECT = 'condition-monitoring-sim'


def locked_for_this_python():
    """{canonical name: version} of the lock's entries whose markers hold here."""
    text = open(LOCK).read().replace('\\\n', ' ')
    pins = {}
    for line in text.splitlines():
        spec = line.split('#')[0].split(' --hash')[0].strip()
        if not spec:
            continue
        req = Requirement(spec)
        if req.marker is not None and not req.marker.evaluate():
            continue
        (only,) = req.specifier
        assert only.operator == '==', f'{spec}: the lock must pin exactly'
        pins[canonicalize_name(req.name)] = only.version
    return pins


def frozen():
    out = subprocess.run([sys.executable, '-m', 'pip', 'freeze', '--all'], check=True,
                         capture_output=True, text=True).stdout
    found = {}
    for line in out.splitlines():
        if line.startswith('#') or line.startswith('-e ') or not line.strip():
            continue
        name, _, version = line.partition('==')
        assert version, f'pip freeze gave an unpinned line: {line!r}'
        found[canonicalize_name(name)] = version
    return found


def bundled_metadata():
    """Canonical names of metadata folders shipped inside installed wheels."""
    names = set()
    for dist in metadata.distributions():
        for f in dist.files or ():
            top = f.parts[0] if f.parts else ''
            if top.endswith('.egg-info') or top.endswith('.dist-info'):
                names.add((canonicalize_name(dist.metadata['Name']),
                           canonicalize_name(top.split('-')[0])))
    return names


@pytest.fixture(scope='module')
def env():
    if not os.path.exists(os.path.join(sys.prefix, '.cm_sim_stamp')):
        pytest.skip('not the environment ./run builds (no .cm_sim_stamp in sys.prefix)')
    return locked_for_this_python(), frozen()


def test_every_locked_distribution_is_installed_at_its_version(env):
    locked, found = env
    wrong = {n: (found.get(n), v) for n, v in locked.items() if found.get(n) != v}
    assert not wrong, f'installed vs locked: {wrong}'


def test_nothing_is_installed_beyond_the_lock(env):
    locked, found = env
    shipped_by = {inner: outer for outer, inner in bundled_metadata() if outer in locked}
    extra = sorted(n for n in found if n not in locked and n != PROJECT
                   and n not in shipped_by)
    assert not extra, f'installed but not in requirements.lock: {extra}'
    # the bundled entries really are the ROS wheels' inner packages, not strays
    assert all(shipped_by[n] in locked for n in found if n in shipped_by)


def test_lock_covers_python_310_to_313():
    """Each supported Python gets exactly one version of every locked package."""
    text = open(LOCK).read().replace('\\\n', ' ')
    reqs = [Requirement(ln.split('#')[0].split(' --hash')[0].strip())
            for ln in text.splitlines() if ln.split('#')[0].strip()]
    for minor in (10, 11, 12, 13):
        env = {'python_version': f'3.{minor}', 'python_full_version': f'3.{minor}.0',
               'sys_platform': 'linux', 'platform_system': 'Linux',
               'platform_machine': 'x86_64', 'os_name': 'posix',
               'implementation_name': 'cpython', 'platform_python_implementation': 'CPython'}
        seen = {}
        for r in reqs:
            if r.marker is None or r.marker.evaluate(env):
                name = canonicalize_name(r.name)
                assert name not in seen, f'Python 3.{minor}: {name} pinned twice'
                seen[name] = str(r.specifier)
        for needed in ('numpy', 'scipy', 'numba', 'ros-jazzy-rclpy', 'mcap', 'pytest', 'pip'):
            assert needed in seen, f'Python 3.{minor}: {needed} missing from the lock'
