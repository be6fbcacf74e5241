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


WORKER_PROBE = '''
import json, os, sys
import rclpy

def test_probe(n, tmp_path_factory):
    # the domain the conftest gave this worker is the one rclpy joins, and a child inherits it
    import subprocess
    rclpy.init()
    try:
        domain = rclpy.get_default_context().get_domain_id()
    finally:
        rclpy.shutdown()
    child = subprocess.run([sys.executable, '-c', 'import os; print(os.environ["ROS_DOMAIN_ID"])'],
                           capture_output=True, text=True, check=True).stdout.strip()
    with open(os.path.join(os.environ['PROBE_OUT'], f'{n}.json'), 'w') as f:
        json.dump({'worker': os.environ.get('PYTEST_XDIST_WORKER'), 'domain': domain,
                   'child': int(child)}, f)
'''


def run_probe(tmp_path, run_env, probe):
    """`./run test` of ``probe`` on 3 workers, the suite's conftest as a plugin; the JSON
    records its tests wrote."""
    import json
    from conftest import BLAS_THREAD_VARS, nested_session_env
    out = tmp_path / 'out'
    out.mkdir()
    env = dict(nested_session_env(run_env), PROBE_OUT=str(out), CM_SIM_TEST_WORKERS='3',
               CM_SIM_TEST_DOMAIN_ID='100')   # the base: workers wrap 100, 101, 1
    # (a fixed base is safe here: rclpy.init alone makes no DDS participant, no traffic)
    # the suite's conftest as a plugin: the probe file lies outside test/
    env['PYTHONPATH'] = os.pathsep.join([os.path.join(ROOT, 'test'), env.get('PYTHONPATH', '')])
    for var in BLAS_THREAD_VARS:
        env.pop(var, None)   # as a worker of this suite sets them: the probe sees its own
    res = subprocess.run([os.path.join(ROOT, 'run'), 'test', '-p', 'conftest',
                          '-p', 'no:cacheprovider', str(probe)],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert 'created: 3/3 workers' in res.stdout, res.stdout[-2000:]
    return [json.loads(p.read_text()) for p in out.iterdir()]


PRIORITY_PROBE = '''
import json, os, subprocess, sys
import pytest

def record(kind, n):
    from threadpoolctl import threadpool_info
    child = subprocess.run([sys.executable, '-c', 'import os; print(os.nice(0))'],
                           capture_output=True, text=True, check=True).stdout.strip()
    with open(os.path.join(os.environ['PROBE_OUT'], f'{kind}{n}.json'), 'w') as f:
        json.dump({'kind': kind, 'worker': os.environ.get('PYTEST_XDIST_WORKER'),
                   'nice': os.nice(0), 'child_nice': int(child),
                   'blas_threads': [i['num_threads'] for i in threadpool_info()
                                    if i['user_api'] == 'blas']}, f)

@pytest.mark.parametrize('n', range(6))
def test_cpu(n):
    import numpy   # noqa: F401  (BLAS loaded)
    record('cpu', n)

@pytest.mark.xdist_group('real_time')
@pytest.mark.parametrize('n', range(4))
def test_real_time(n):
    import numpy   # noqa: F401
    record('rt', n)
'''


def test_real_time_tests_keep_priority_beside_lowered_workers(tmp_path, run_env):
    """`./run test` on 3 workers: the real-time group all on one worker at the caller's
    priority (its child processes too), handed out first; every other test on a worker
    whose niceness is raised by conftest.WORKER_NICE; one BLAS thread in every worker."""
    from conftest import WORKER_NICE
    probe = tmp_path / 'test_probe.py'
    probe.write_text(PRIORITY_PROBE)
    seen = run_probe(tmp_path, run_env, probe)
    assert len(seen) == 10, seen
    base = os.nice(0)
    rt = [s for s in seen if s['kind'] == 'rt']
    assert len({s['worker'] for s in rt}) == 1, rt
    assert all(s['nice'] == s['child_nice'] == base for s in rt), rt
    cpu = [s for s in seen if s['kind'] == 'cpu']
    assert all(s['nice'] == s['child_nice'] == min(19, base + WORKER_NICE) for s in cpu), cpu
    assert all(s['blas_threads'] and set(s['blas_threads']) == {1} for s in seen), seen


def test_parallel_workers_each_get_their_own_domain(tmp_path, run_env):
    """`./run test` on several workers: every worker's rclpy and its children on a domain no
    other worker of the session uses, all in 1..101, after the base the session drew."""
    probe = tmp_path / 'test_probe.py'
    probe.write_text(WORKER_PROBE + "\nimport pytest\n"
                     "test_probe = pytest.mark.parametrize('n', range(12))(test_probe)\n")
    seen = run_probe(tmp_path, run_env, probe)
    assert len(seen) == 12
    by_worker = {}
    for s in seen:
        assert s['child'] == s['domain'], s
        by_worker.setdefault(s['worker'], set()).add(s['domain'])
    assert len(by_worker) >= 2, by_worker          # the 12 tests were shared out
    assert all(len(d) == 1 for d in by_worker.values()), by_worker
    want = {'gw0': {100}, 'gw1': {101}, 'gw2': {1}}
    assert all(by_worker[w] == want[w] for w in by_worker), by_worker
