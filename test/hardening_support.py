"""Helpers shared by the node tests (test_hardening_*.py, test_diagnostics_node.py):
a /diagnostics watcher, resident memory of a process, and parameter changes through the
SetParameters service (the runner's own client, condition_monitoring_sim.graph)."""
import math
import re
import threading
import time

from conftest import wait_for

from cm_base.messages import level_name, time_to_seconds
from cm_base.status import merge_statuses, status_node


class StatusWatcher:
    """Keeps, per update seen on /diagnostics, the status of the node that publishes
    ``name`` (e.g. 'ns/diagnostics: modal tracking'):
    (level name, message, {key: value}, wall time of arrival, hardware_id, header stamp s).

    ``task=False`` (default): the node's overall status, its task statuses of that update
    merged (cm_base.status.merge_tasks: the worst level, its messages, the bad-input and
    audit words; every task's values). ``task=True``: the status ``name`` alone."""

    def __init__(self, node, name='diagnostics: modal tracking', task=False):
        from diagnostic_msgs.msg import DiagnosticArray
        self.name, self.task = name, task
        self.lock = threading.Lock()
        self.history = []
        node.create_subscription(DiagnosticArray, '/diagnostics', self._cb, 100)

    def _cb(self, msg):
        now = time.monotonic()
        stamp = time_to_seconds(msg.header.stamp)
        for s in msg.status:
            if s.name != self.name:
                continue
            if self.task:
                entry = (level_name(s.level), s.message, {v.key: v.value for v in s.values})
            else:
                node = status_node(s.name)
                st = merge_statuses(x for x in msg.status if status_node(x.name) == node)[node]
                entry = (st.level.name, st.message, st.values)
            with self.lock:
                self.history.append(entry + (now, s.hardware_id, stamp))

    def last(self):
        with self.lock:
            return self.history[-1] if self.history else None

    def since(self, wall_s):
        with self.lock:
            return [h for h in self.history if h[3] >= wall_s]

    def wait(self, pred, timeout_s):
        """The first status (from now on, the latest one each poll) satisfying ``pred``."""
        def check():
            st = self.last()
            return st if st is not None and pred(st) else None
        return wait_for(check, timeout_s, 0.1)


def is_baseline_ok(st):
    """OK with a learnt baseline (not just 'learning', not STALE)."""
    return st[0] == 'OK' and 'modes at baseline' in st[1]


def mode_values(kv, what='hz'):
    """{mode index: value} of the KeyValues mode_<i>_hz / mode_<i>_baseline_hz / ...

    Modes whose value is NaN (a tracked mode not seen in this window) are left out."""
    out = {}
    for k, v in kv.items():
        m = re.fullmatch(rf'mode_(\d+)_{what}', k)
        if m and math.isfinite(float(v)):
            out[int(m.group(1))] = float(v)
    return out


def rss_mb(pid):
    """Resident set size (MB) of a process, from /proc/<pid>/status (VmRSS, kB)."""
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError(f'no VmRSS for pid {pid}')


def set_parameters(node, node_path, timeout_s=20.0, **values):
    """SetParameters on ``/node_path`` from ``node`` (spun elsewhere): (ok, reason).
    The scenario runner's client, so the tests exercise the same code path."""
    from cm_base.remote import try_set_parameters
    return try_set_parameters(node, node_path.lstrip('/'), values, timeout_s)


def get_parameter(node, node_path, name, timeout_s=20.0):
    """Current value of one parameter of ``/node_path`` (GetParameters service)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    from cm_base.remote import call_service
    res = call_service(node, GetParameters, f'/{node_path.lstrip("/")}/get_parameters',
                       GetParameters.Request(names=[name]), timeout_s)
    return parameter_value_to_python(res.values[0])
