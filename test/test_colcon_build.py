"""The ROS-workspace route: `colcon build` installs every executable where `ros2 run` looks.

Runs colcon (colcon-common-extensions + colcon-ros from PyPI) on the repository
with build/, install/ and log/ all in a temporary folder, then starts each
installed console script with ``--help`` from the install tree (not the editable
checkout). An executable whose module is not in the repository yet is an
expected failure, decided from the file system so the check turns real as soon
as that area lands. Then `colcon test` on a quick subset of the tests, and `colcon
test-result` reporting every one of them.
"""
import ast
import os
import re
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = 'condition_monitoring_sim'


def console_scripts():
    """name -> 'module:function' from setup.py's entry_points (read, not executed)."""
    tree = ast.parse(open(os.path.join(REPO, 'setup.py')).read())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    specs = [ast.literal_eval(e) for e in value.elts]
                    return {s.split('=')[0].strip(): s.split('=')[1].strip() for s in specs}
    raise AssertionError('no console_scripts in setup.py')


def module_in_repo(target):
    module = target.split(':')[0]
    base = os.path.join(REPO, *module.split('.'))
    return os.path.exists(base + '.py') or os.path.exists(os.path.join(base, '__init__.py'))


def colcon(*args, cwd, timeout=240):
    cmd = [sys.executable, '-m', 'colcon', '--log-base', str(cwd / 'log'), *args]
    return subprocess.run(cmd, cwd=str(cwd), capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp('colcon_ws')
    res = colcon('build', '--base-paths', REPO, '--build-base', str(ws / 'build'),
                 '--install-base', str(ws / 'install'), '--event-handlers', 'console_direct-',
                 cwd=ws)
    assert res.returncode == 0, res.stdout + res.stderr
    prefix = ws / 'install' / PKG
    site = prefix / 'lib' / f'python{sys.version_info[0]}.{sys.version_info[1]}' / 'site-packages'
    assert site.is_dir(), f'no site-packages in {prefix}'
    env = dict(os.environ)
    # what `source install/setup.bash` does for this package (the wheels' prefix stays too)
    env['PYTHONPATH'] = os.pathsep.join([str(site)] + [p for p in
                                         env.get('PYTHONPATH', '').split(os.pathsep) if p])
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(prefix), sys.prefix])
    return ws, prefix, env


def test_colcon_lists_an_ament_python_package(tmp_path):
    res = colcon('list', '--base-paths', REPO, cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    rows = [ln.split('\t') for ln in res.stdout.splitlines() if ln.strip()]
    ours = [r for r in rows if r[0] == PKG]
    assert ours, res.stdout
    assert ours[0][-1] == '(ros.ament_python)', ours


def test_build_leaves_repository_clean(workspace):
    for d in ('build', 'install', 'log'):
        assert not os.path.exists(os.path.join(REPO, d)), f'colcon wrote {d}/ into the repository'


def test_install_tree(workspace):
    ws, prefix, env = workspace
    share = prefix / 'share' / PKG
    assert (share / 'package.xml').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG).is_file()
    assert (share / 'launch' / 'gearbox_sim.launch.py').is_file()
    # the installed package is the one imported, not the editable checkout
    res = subprocess.run([sys.executable, '-c', f'import {PKG}; print({PKG}.__file__)'],
                         env=env, capture_output=True, text=True, timeout=60, cwd=str(ws))
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().startswith(str(prefix)), res.stdout


def _script_params():
    for name, target in console_scripts().items():
        marks = [] if module_in_repo(target) else [pytest.mark.xfail(
            reason=f'{target} not in the repository yet', strict=True)]
        yield pytest.param(name, target, marks=marks, id=name)


@pytest.mark.parametrize('name,target', list(_script_params()))
def test_executable_installed_and_starts(workspace, name, target):
    ws, prefix, env = workspace
    exe = prefix / 'lib' / PKG / name
    assert exe.is_file() and os.access(exe, os.X_OK), f'{exe} missing'
    res = subprocess.run([str(exe), '--help'], env=env, capture_output=True, text=True,
                         timeout=120, cwd=str(ws))
    assert res.returncode == 0, res.stdout + res.stderr
    assert 'usage' in res.stdout.lower(), res.stdout


# colcon test runs the package's own pytest suite from the source tree against the install
# tree; the whole suite takes 15+ minutes, so a quick subset is given as pytest arguments
QUICK_TESTS = ('test/test_package_deps.py', 'test/test_messages.py')


def test_colcon_test_runs_the_tests_and_test_result_reports_them(workspace):
    ws, prefix, env = workspace
    results = ws / 'test_results'
    res = colcon('test', '--base-paths', REPO, '--build-base', str(ws / 'build'),
                 '--install-base', str(ws / 'install'), '--test-result-base', str(results),
                 '--packages-select', PKG, '--event-handlers', 'console_direct-',
                 '--pytest-args', *QUICK_TESTS, cwd=ws, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    junit = results / PKG / 'pytest.xml'
    assert junit.is_file(), f'no {junit}: ' + res.stdout
    report = colcon('test-result', '--test-result-base', str(results), '--all', cwd=ws)
    assert report.returncode == 0, report.stdout + report.stderr
    summary = re.search(r'Summary: (\d+) tests, (\d+) errors, (\d+) failures, (\d+) skipped',
                        report.stdout)
    assert summary, report.stdout
    tests, errors, failures, _ = map(int, summary.groups())
    # every test of the chosen files ran (colcon writes a one-test placeholder if pytest did not)
    collected = subprocess.run([sys.executable, '-m', 'pytest', '--collect-only', '-q',
                                *QUICK_TESTS], cwd=REPO, capture_output=True, text=True,
                               timeout=120).stdout
    want = int(re.search(r'(\d+) tests? collected', collected).group(1))
    assert (tests, errors, failures) == (want, 0, 0), report.stdout
    xml = junit.read_text()
    for path in QUICK_TESTS:
        assert f'classname="{PKG}.test.{os.path.basename(path)[:-3]}' in xml, path
