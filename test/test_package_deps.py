"""A ROS user's route (issue 34): `rosdep install` installs what package.xml declares
and nothing else, so every module the package imports must be declared there by its
rosdep key, or be optional (no key: guarded by ``except ImportError``, given as a
setup.py extra, and the feature that needs it says so). Also: the release metadata
bloom and catkin_pkg read (package.xml, CHANGELOG.rst) is valid and in step.

The checker reads the sources with ast (every module of the package's Python packages
and the installed launch files; the tests separately, against exec + test depends), so
an import hidden in a function is seen too. Its own tests feed it synthetic sources and
package.xml files, to show that each rule can fail.
"""
import ast
import glob
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from importlib import metadata

import pytest
from packaging.requirements import Requirement

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DIST = 'condition_monitoring_sim'

# module -> rosdep key, each checked against ros/rosdistro (rosdep/python.yaml and base.yaml;
# the ROS packages in jazzy/distribution.yaml) at commit 8468e88 (2026-08-22)
ROS_PACKAGES = ('ament_index_python', 'builtin_interfaces', 'diagnostic_msgs', 'launch',
                'launch_ros', 'lifecycle_msgs', 'rcl_interfaces', 'rclpy', 'rosgraph_msgs',
                'sensor_msgs', 'std_msgs', 'std_srvs')
ROSDEP_KEYS = {
    **{name: name for name in ROS_PACKAGES},
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'numba': 'python3-numba',
    'llvmlite': 'python3-numba',         # numba's compiler: installed with it
    'matplotlib': 'python3-matplotlib',
    'mcap': 'mcap-ros2-support',         # a pip key: mcap-ros2-support brings mcap,
    'mcap_ros2': 'mcap-ros2-support',
    'lz4': 'mcap-ros2-support',          # and mcap its lz4 and zstandard
    'zstandard': 'mcap-ros2-support',
    'pytest': 'python3-pytest',
    'rosbags': 'python3-rosbags-pip',
    'packaging': 'python3-packaging',
    'catkin_pkg': 'python3-catkin-pkg-modules',
}
# declared though no module of that name is imported
KEYS_WITHOUT_MODULE = {'ros2launch'}    # the `ros2 launch` verb, for launch/*.py
# no rosdep key: optional, so guarded wherever imported; module -> its setup.py extra
OPTIONAL = {'threadpoolctl': 'blas', 'dask': 'fleet', 'distributed': 'fleet',
            'pyarrow': 'parquet', 'pyuff': 'uff', 'xdist': 'test'}
DIST_OF = {'xdist': 'pytest-xdist'}      # module -> its distribution, where they differ
IMPORT_ERRORS = {'ImportError', 'ModuleNotFoundError'}


def declared(package_xml: str, tags=('depend', 'exec_depend')) -> set:
    """The rosdep keys package.xml (its text) declares under ``tags``."""
    root = ET.fromstring(package_xml)
    return {e.text.strip() for tag in tags for e in root.findall(tag) if e.text}


def _catches_import_error(handler: ast.ExceptHandler) -> bool:
    if handler.type is None:            # a bare except catches it too
        return True
    types = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
    return any(getattr(t, 'id', getattr(t, 'attr', None)) in IMPORT_ERRORS for t in types)


def imports(source: str, own: set) -> list:
    """(top-level module, line, guarded) of each absolute import of a module that is
    neither the standard library's nor in ``own``; guarded: in the body of a ``try``
    whose handler catches ImportError, at any depth (module level or in a function)."""
    found = []

    def visit(node, guarded):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                ([node.module] if node.level == 0 and node.module else [])
            for name in names:
                top = name.split('.')[0]
                if top not in sys.stdlib_module_names and top not in own:
                    found.append((top, node.lineno, guarded))
            return
        if isinstance(node, (ast.Try, getattr(ast, 'TryStar', ast.Try))):
            inner = guarded or any(_catches_import_error(h) for h in node.handlers)
            for child in node.body:
                visit(child, inner)
            for child in node.handlers + node.orelse + node.finalbody:
                visit(child, guarded)
            return
        for child in ast.iter_child_nodes(node):
            visit(child, guarded)

    visit(ast.parse(source), False)
    return found


def problems(sources: dict, package_xml: str, own: set, tags=('depend', 'exec_depend')) -> list:
    """What a ROS install from package.xml would lack: one line per bad import, for
    ``sources`` ({path: text}) against the keys ``tags`` declare, plus declared keys
    that are not rosdep keys of this table."""
    keys = declared(package_xml, tags)
    out = []
    for path, text in sorted(sources.items()):
        for module, line, guarded in imports(text, own):
            where = f'{path}:{line}: {module}'
            if module in OPTIONAL:
                if not guarded:
                    out.append(f'{where} has no rosdep key: import it under '
                               "try/except ImportError and say what to install")
            elif module not in ROSDEP_KEYS:
                out.append(f'{where}: no rosdep key known (check rosdistro, then add it '
                           'to ROSDEP_KEYS, or to OPTIONAL if it has none)')
            elif ROSDEP_KEYS[module] not in keys:
                out.append(f'{where} needs <{tags[-1]}>{ROSDEP_KEYS[module]}</{tags[-1]}>')
    known = set(ROSDEP_KEYS.values()) | KEYS_WITHOUT_MODULE
    out += [f'package.xml: {k} is not a rosdep key this check knows' for k in sorted(keys - known)]
    return out


def _read(path):
    with open(path, encoding='utf-8') as f:
        return f.read()


def package_sources() -> dict:
    """Every module of the Python packages setup.py installs, and the launch files."""
    paths = []
    for init in glob.glob(os.path.join(REPO, '*', '__init__.py')):
        if os.path.basename(os.path.dirname(init)) not in ('test', 'benchmarks'):
            paths += glob.glob(os.path.join(os.path.dirname(init), '**', '*.py'), recursive=True)
    paths += glob.glob(os.path.join(REPO, 'launch', '*.py'))
    return {os.path.relpath(p, REPO): _read(p) for p in paths}


def own_packages() -> set:
    return {os.path.basename(os.path.dirname(p))
            for p in glob.glob(os.path.join(REPO, '*', '__init__.py'))}


PACKAGE_XML = _read(os.path.join(REPO, 'package.xml'))


# -- the package as it is -------------------------------------------------------------------

def test_every_import_of_the_package_is_declared_or_optional():
    sources = package_sources()
    assert len(sources) > 40 and 'launch/scenario.launch.py' in sources, sorted(sources)
    assert problems(sources, PACKAGE_XML, own_packages()) == []


def test_every_import_of_the_tests_is_declared():
    test_dir = os.path.join(REPO, 'test')
    sources = {os.path.relpath(p, REPO): _read(p) for p in glob.glob(os.path.join(test_dir, '*.py'))}
    # the tests' helpers and the repository's benchmark modules (benchmarks/ on the path)
    local = sources.keys() | set(glob.glob(os.path.join(REPO, 'benchmarks', '*.py')))
    own = own_packages() | {os.path.splitext(os.path.basename(p))[0] for p in local}
    assert problems(sources, PACKAGE_XML, own,
                    tags=('depend', 'exec_depend', 'test_depend')) == []


def test_every_declared_key_is_in_rosdistro():
    """Against a checkout of ros/rosdistro named by CM_SIM_ROSDISTRO (skipped without
    one): each key is a rosdep key (rosdep/*.yaml) or a package released into Jazzy."""
    import yaml
    root = os.environ.get('CM_SIM_ROSDISTRO')
    if not root:
        pytest.skip('set CM_SIM_ROSDISTRO to a ros/rosdistro checkout')
    keys = set()
    for name in ('python.yaml', 'base.yaml'):
        keys |= set(yaml.safe_load(_read(os.path.join(root, 'rosdep', name))))
    repos = yaml.safe_load(_read(os.path.join(root, 'jazzy', 'distribution.yaml')))['repositories']
    for repo, entry in repos.items():
        release = entry.get('release') or {}
        keys |= set(release.get('packages') or ([repo] if 'version' in release else []))
    tags = ('depend', 'exec_depend', 'test_depend', 'build_depend', 'buildtool_depend')
    assert sorted(declared(PACKAGE_XML, tags) - keys) == []


def _requires():
    return [Requirement(r) for r in metadata.requires(DIST) or []]


def test_optional_modules_are_extras_not_install_requires():
    reqs = _requires()
    core = {r.name for r in reqs if r.marker is None}
    for module, extra in OPTIONAL.items():
        assert module not in core, f'{module} is optional, not an install requirement'
        assert any(r.name == DIST_OF.get(module, module) and r.marker.evaluate({'extra': extra})
                   for r in reqs if r.marker is not None), f'no extra {extra!r} gives {module}'


def test_colcon_test_finds_pytest_in_the_test_extra():
    # colcon's pytest step runs only for a package whose 'test' extra names pytest
    assert any(r.name == 'pytest' and r.marker is not None and r.marker.evaluate({'extra': 'test'})
               for r in _requires())


# -- the checker fails where it must ----------------------------------------------------------

XML = '<package format="3"><name>p</name>{}</package>'
OWN = {'mine'}


def _xml(*keys, tag='exec_depend'):
    return XML.format(''.join(f'<{tag}>{k}</{tag}>' for k in keys))


def test_checker_flags_an_undeclared_import_and_passes_a_declared_one():
    src = {'mine/a.py': 'import os\nimport numba\nfrom mine import b\nfrom . import c\n'}
    assert problems(src, _xml('python3-numpy'), OWN) == [
        'mine/a.py:2: numba needs <exec_depend>python3-numba</exec_depend>']
    assert problems(src, _xml('python3-numba'), OWN) == []
    # an import inside a function is read too, and a test_depend does not cover the nodes
    src = {'mine/a.py': 'def f():\n    from scipy import signal\n'}
    assert len(problems(src, _xml('python3-scipy', tag='test_depend'), OWN)) == 1
    assert problems(src, _xml('python3-scipy', tag='test_depend'), OWN,
                    tags=('exec_depend', 'test_depend')) == []


def test_checker_flags_an_unguarded_optional_import():
    for body in ('import dask\n',
                 'def f():\n    from distributed import Client\n',
                 'try:\n    import threadpoolctl\nexcept ValueError:\n    pass\n',
                 'try:\n    pass\nexcept ImportError:\n    import dask\n'):
        found = problems({'mine/a.py': body}, _xml(), OWN)
        assert len(found) == 1 and 'has no rosdep key' in found[0], (body, found)
    for body in ('try:\n    import dask\nexcept ImportError:\n    dask = None\n',
                 'def f():\n    try:\n        from distributed import Client\n'
                 '    except (OSError, ModuleNotFoundError):\n        raise SystemExit(2)\n'):
        assert problems({'mine/a.py': body}, _xml(), OWN) == [], body


def test_checker_flags_modules_and_keys_it_does_not_know():
    found = problems({'mine/a.py': 'import torch\n'}, _xml('python3-numpy', 'python3-torch'), OWN)
    assert found == ['mine/a.py:1: torch: no rosdep key known (check rosdistro, then add it to '
                     'ROSDEP_KEYS, or to OPTIONAL if it has none)',
                     'package.xml: python3-torch is not a rosdep key this check knows']


# -- optional at run time ---------------------------------------------------------------------

HIDE_OPTIONAL = ('import sys\n'
                 f'for _m in {sorted(OPTIONAL)!r}:\n'
                 '    sys.modules[_m] = None   # import fails, as where they are not installed\n')


def _python(code, timeout=120):
    return subprocess.run([sys.executable, '-c', HIDE_OPTIONAL + code], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO)


def test_without_optional_modules_every_executable_loads():
    eps = [ep for ep in metadata.distribution(DIST).entry_points if ep.group == 'console_scripts']
    assert {'gearbox_sim', 'diagnostics', 'cm_sim'} <= {ep.name for ep in eps}
    code = ('import importlib\n'
            f'for spec in {sorted(ep.value for ep in eps)!r}:\n'
            '    module, _, fn = spec.partition(":")\n'
            '    assert callable(getattr(importlib.import_module(module), fn)), spec\n'
            f'assert not any(sys.modules.get(m) for m in {sorted(OPTIONAL)!r})\n'
            'print("loaded")\n')
    res = _python(code)
    assert res.returncode == 0 and res.stdout.strip() == 'loaded', res.stdout + res.stderr


def test_without_threadpoolctl_diagnostics_runs_and_says_so_once():
    # two diagnostics nodes configured and activated in one process (as node_host holds
    # them): both run, and the log says once that the BLAS limit is not enforced
    code = ('import rclpy\n'
            'from rclpy.parameter import Parameter\n'
            'from cm_base.node_utils import release_nodes\n'
            'from cm_base.rosenv import prepare_ros_environment\n'
            'from diagnostics.node import DiagnosticsNode\n'
            'prepare_ros_environment()\n'
            'rclpy.init()\n'
            'nodes = [DiagnosticsNode(namespace=f"/d{i}", parameter_overrides=['
            'Parameter("autostart", value=False)]) for i in range(2)]\n'
            'for n in nodes:\n'
            '    n.autostart()\n'
            '    assert n._blas_limit is None\n'
            'release_nodes(nodes)\n'
            'print("ran", len(nodes))\n')
    res = _python(code)
    assert res.returncode == 0 and res.stdout.strip() == 'ran 2', res.stdout + res.stderr
    from diagnostics.node import BLAS_UNLIMITED
    assert res.stderr.count(BLAS_UNLIMITED) == 1, res.stderr


def test_without_dask_fleet_analyze_says_what_to_install(tmp_path):
    bag = tmp_path / 'notes.mcap'
    bag.write_text('not a bag\n')
    cli = 'from condition_monitoring_sim.cli import main\nsys.exit(main({!r}))\n'
    for extra in ([], ['--workers', '2'], ['--scheduler', 'tcp://127.0.0.1:1']):
        res = _python(cli.format(['fleet-analyze', str(bag), '--no-progress', *extra]))
        assert res.returncode == 2, res.stdout + res.stderr
        assert res.stderr == ("cm_sim fleet-analyze: error: needs dask and distributed: "
                              "pip install 'dask[distributed]'\n"), res.stderr
    # --workers 0 needs no cluster: the run goes on, the file listed as not a bag
    res = _python(cli.format(['fleet-analyze', str(bag), '--no-progress', '--workers', '0']))
    assert res.returncode == 0, res.stdout + res.stderr
    assert 'notes.mcap' in res.stdout and 'dask' not in res.stderr, res.stdout + res.stderr


# -- release metadata (bloom, catkin_pkg) -------------------------------------------------------

def test_package_xml_is_release_ready():
    package = pytest.importorskip('catkin_pkg.package')
    pkg = package.parse_package(os.path.join(REPO, 'package.xml'))
    pkg.validate()           # raises InvalidPackage on what bloom would refuse
    assert pkg.name == DIST and pkg.version == metadata.version(DIST)
    assert re.fullmatch(r'\d+\.\d+\.\d+', pkg.version)
    assert pkg.description and pkg.licenses == ['Apache-2.0']
    assert all(m.email and '@' in m.email and m.name for m in pkg.maintainers)
    assert pkg.get_build_type() == 'ament_python'


def test_changelog_has_the_package_version_first():
    changelog = pytest.importorskip('catkin_pkg.changelog')
    log = changelog.get_changelog_from_path(REPO, DIST)
    assert log is not None, 'no CHANGELOG.rst'
    versions = [v for v, _, _ in log.foreach_version()]
    assert versions and versions[0] == declared_version(), versions
    assert log.get_content_of_version(versions[0])


def declared_version() -> str:
    return ET.fromstring(PACKAGE_XML).findtext('version').strip()
