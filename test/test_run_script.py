"""`./run` works from any directory: user paths are relative to the caller."""
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(ROOT, 'bags', 'sample_gearbox_crack.mcap')


@pytest.fixture
def run_env():
    # only meaningful in the environment ./run builds (it would rebuild another)
    if not os.path.exists(os.path.join(sys.prefix, '.cm_sim_stamp')):
        pytest.skip('not the environment ./run builds')
    # this very environment, never rebuilt under the running suite
    return dict(os.environ, CM_SIM_VENV=sys.prefix, CM_SIM_SKIP_SETUP='1')


def test_relative_paths_are_the_callers(tmp_path, run_env):
    shutil.copy(SAMPLE, tmp_path / 'mine.mcap')
    info = subprocess.run([os.path.join(ROOT, 'run'), 'cm_sim', 'bag', 'info', 'mine.mcap'],
                          cwd=tmp_path, env=run_env, capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    assert '/gearbox/vibration' in info.stdout
    exp = subprocess.run([os.path.join(ROOT, 'run'), 'cm_sim', 'bag', 'export', 'mine.mcap',
                          '--topic', '/gearbox/vibration', '--csv', 'vib.csv'],
                         cwd=tmp_path, env=run_env, capture_output=True, text=True, timeout=120)
    assert exp.returncode == 0, exp.stderr
    assert (tmp_path / 'vib.csv').stat().st_size > 1000
    assert not os.path.exists(os.path.join(ROOT, 'vib.csv'))


def test_test_command_from_another_directory(tmp_path, run_env):
    from conftest import nested_session_env
    res = subprocess.run([os.path.join(ROOT, 'run'), 'test', '-q', '-p', 'no:cacheprovider',
                          os.path.join(ROOT, 'test', 'test_environment_lock.py')],
                         cwd=tmp_path, env=nested_session_env(run_env), capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert 'passed' in res.stdout
