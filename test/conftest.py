"""Shared test fixtures: local-only DDS on a random domain, real node processes,
and an in-process rclpy node spun on a background thread."""
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import pytest

# One BLAS thread per pytest-xdist worker, set before numpy loads OpenBLAS: several workers
# on 2 cores, each with a pool of spinning BLAS threads, oversubscribe the cores; the node
# processes a worker starts inherit it (the diagnostics node limits itself to one anyway).
BLAS_THREAD_VARS = ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS')
if 'PYTEST_XDIST_WORKER' in os.environ:
    for _var in BLAS_THREAD_VARS:
        os.environ.setdefault(_var, '1')

# DDS stays on this machine, on a domain of its own per test session (ARCHITECTURE §3); IDs
# above 101 put DDS ports in Linux's ephemeral range (32768-60999), where they collide.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
MAX_DOMAIN_ID = 101


def session_domain_ids():
    """The domain of each pytest-xdist worker of this session (one entry when serial).

    The base is drawn once, in the controller (or given as CM_SIM_TEST_DOMAIN_ID), and put
    in the environment the workers inherit, so worker k takes base + k (wrapping in
    1..101): no two workers of a session share a domain, and a random base keeps
    sessions of other users apart as the serial suite always did.
    """
    base = os.environ.get('CM_SIM_TEST_DOMAIN_ID')
    if base is None:
        base = str(random.SystemRandom().randint(1, MAX_DOMAIN_ID))
        os.environ['CM_SIM_TEST_DOMAIN_ID'] = base
    count = int(os.environ.get('PYTEST_XDIST_WORKER_COUNT', '1'))
    if count > MAX_DOMAIN_ID:
        raise RuntimeError(f'{count} pytest-xdist workers: at most {MAX_DOMAIN_ID} domains')
    return [(int(base) - 1 + k) % MAX_DOMAIN_ID + 1 for k in range(count)]


def worker_index():
    """0 serially and in worker gw0, k in worker gwk."""
    return int(os.environ.get('PYTEST_XDIST_WORKER', 'gw0')[2:] or 0)


# before rclpy is initialised; node processes the tests start inherit it
os.environ['ROS_DOMAIN_ID'] = str(session_domain_ids()[worker_index()])


def nested_session_env(env=None):
    """Environment for a pytest session a test starts (``./run test`` inside the suite): its
    domains begin after this session's, and it is no worker of ours."""
    env = dict(os.environ if env is None else env)
    for k in [k for k in env if k.startswith('PYTEST_XDIST_')]:
        del env[k]
    env['CM_SIM_TEST_DOMAIN_ID'] = str(session_domain_ids()[-1] % MAX_DOMAIN_ID + 1)
    return env
os.environ.setdefault('RCUTILS_LOGGING_BUFFERED_STREAM', '0')

from condition_monitoring_sim.graph import param_text  # noqa: E402
from cm_base.rosenv import prepare_ros_environment  # noqa: E402

prepare_ros_environment()


# Streams through node processes that must keep pace with the sim as it runs: two of these
# side by side on 2 cores (4 workers, a busy machine) lost input and failed (stale inputs,
# dropped blocks, late ERRORs), so under ``--dist loadgroup`` they share one worker.
REAL_TIME_FILES = {
    'test_demo.py', 'test_compactor_node.py', 'test_diagnostics_node.py', 'test_gearbox_node.py',
    'test_multihost.py', 'test_fleet.py',
    'test_hardening_fuzz.py', 'test_hardening_restart.py', 'test_hardening_soak.py',
    'test_hardening_stream.py',
}


REAL_TIME_GROUP = 'real_time'
# Niceness a worker takes before its first test that is not real-time: beside CPU-bound
# workers the real-time worker (and the node processes it starts) gets the cores first.
WORKER_NICE = int(os.environ.get('CM_SIM_TEST_NICE', '10'))
_niced = False


def is_real_time(item):
    """True for a test of the real-time xdist group (REAL_TIME_FILES or marked)."""
    mark = item.get_closest_marker('xdist_group')
    return mark is not None and REAL_TIME_GROUP in (*mark.args, mark.kwargs.get('name'))


def lower_priority(increment):
    """Raise the niceness of every thread of this process by ``increment`` (Linux keeps one
    per thread: OpenBLAS and rclpy threads started before this are included)."""
    for tid in os.listdir('/proc/self/task'):
        try:
            now = os.getpriority(os.PRIO_PROCESS, int(tid))
            os.setpriority(os.PRIO_PROCESS, int(tid), min(19, now + increment))
        except (ProcessLookupError, PermissionError):
            pass   # a thread that ended meanwhile


def pytest_runtest_setup(item):
    """In a pytest-xdist worker, before its first test that is not real-time: lower the
    worker's priority (its later threads and processes inherit it). The real-time group
    is the first unit handed out (RealTimeFirstScheduling), so its worker stays at normal
    priority until those tests are done."""
    global _niced
    if _niced or WORKER_NICE <= 0 or 'PYTEST_XDIST_WORKER' not in os.environ \
            or is_real_time(item):
        return
    _niced = True
    lower_priority(WORKER_NICE)


@pytest.hookimpl(optionalhook=True)   # no such hook with -p no:xdist
def pytest_xdist_make_scheduler(config, log):
    """``--dist loadgroup`` with the real-time group handed out first (to the first
    worker), before any CPU-bound unit could lower that worker's priority."""
    if config.getvalue('dist') != 'loadgroup':
        return None
    try:     # this hook runs under xdist only; pytest-xdist is the [test] extra's
        from xdist.scheduler import LoadGroupScheduling
    except ImportError:
        return None

    class RealTimeFirstScheduling(LoadGroupScheduling):
        def _assign_work_unit(self, node):
            if REAL_TIME_GROUP in self.workqueue:
                self.workqueue.move_to_end(REAL_TIME_GROUP, last=False)
            super()._assign_work_unit(node)

    return RealTimeFirstScheduling(config, log)


def pytest_configure(config):
    # the marker is pytest-xdist's; registered here too so -p no:xdist runs without warnings
    config.addinivalue_line('markers', 'xdist_group(name): tests that share one xdist worker')


def pytest_collection_modifyitems(config, items):
    """Under ``--dist loadgroup``, keep the tests of a file with a module- or class-scoped
    fixture on one worker, so that fixture (a colcon build, a recorded bag) is made once,
    and the real-time streaming files on one worker between them; every other test goes
    to whichever worker is free."""
    for item in items:
        info = getattr(item, '_fixtureinfo', None)
        if info is None or item.get_closest_marker('xdist_group'):
            continue
        if os.path.basename(str(item.fspath)) in REAL_TIME_FILES:
            item.add_marker(pytest.mark.xdist_group(REAL_TIME_GROUP))
            continue
        scopes = {d.scope for defs in info.name2fixturedefs.values() for d in defs}
        if scopes & {'module', 'class', 'package'}:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split('::')[0]))
    # ./run test's two parts of a whole-suite run: the real-time tests alone first, then
    # the rest on workers (CM_SIM_TEST_PART, set by the run script)
    part = os.environ.get('CM_SIM_TEST_PART')
    if part in ('real_time', 'rest'):
        keep = [it for it in items if is_real_time(it) == (part == 'real_time')]
        config.hook.pytest_deselected(items=[it for it in items if it not in keep])
        items[:] = keep


def executable(name):
    """Path of one of the package's executables in the environment running the tests."""
    path = os.path.join(os.path.dirname(sys.executable), name)
    if os.path.exists(path):
        return path
    found = shutil.which(name)
    if not found:
        pytest.fail(f'executable {name} not installed in this environment')
    return found


def wait_for(predicate, timeout_s, interval_s=0.05):
    """Poll ``predicate`` until it is truthy or ``timeout_s`` passes; return its last value."""
    end = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value or time.monotonic() > end:
            return value
        time.sleep(interval_s)


class NodeProcess:
    """A package executable run as a real process, output kept in a log file."""

    def __init__(self, name, params=None, args=(), ros_args=(), log_dir='.', env=None):
        cmd = [executable(name), *args]
        ros = list(ros_args)
        for k, v in (params or {}).items():
            ros += ['-p', f'{k}:={param_text(v)}']
        if ros:
            cmd += ['--ros-args', *ros]
        self.cmd = cmd
        self.log_path = os.path.join(log_dir, f'{name}-{os.getpid()}-{id(self)}.log')
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT,
                                     env={**os.environ, **(env or {})})

    def output(self):
        if not self._log.closed:  # still readable after stop()
            self._log.flush()
        with open(self.log_path) as f:
            return f.read()

    def alive(self):
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGINT, timeout_s=10.0):
        """Signal the process and wait; returns its exit code (SIGKILL after the timeout)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode


@pytest.fixture
def node_process(tmp_path):
    """Factory: ``node_process('gearbox_sim', params={...})``; all are stopped at teardown."""
    started = []

    def start(name, **kw):
        kw.setdefault('log_dir', str(tmp_path))
        p = NodeProcess(name, **kw)
        started.append(p)
        return p

    yield start
    for p in started:
        p.stop()


@pytest.fixture(scope='session')
def rclpy_context():
    import rclpy
    rclpy.init()
    yield
    rclpy.try_shutdown()


@pytest.fixture
def ros_node(rclpy_context, request):
    """An rclpy node in the test process, spun on a background thread."""
    from rclpy.executors import SingleThreadedExecutor
    import rclpy
    from cm_base.node_utils import spin_in_thread
    name = 'test_' + ''.join(c if c.isalnum() else '_' for c in request.node.name)[:60]
    node = rclpy.create_node(name)
    # not MultiThreadedExecutor: it falls behind high-rate streams (see node_utils.run_node)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    thread = spin_in_thread(executor, name)
    yield node
    executor.shutdown(timeout_sec=2)
    node.destroy_node()
    thread.join(2)
