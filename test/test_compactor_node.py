"""compactor_sim node over real DDS: topics, shapes, rates, runtime parameters, refusals."""
import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import Image
from std_msgs.msg import Float64MultiArray

from compactor_sim.runtime import ACCEL_COLUMNS, STATE_FIELDS
from cm_base.messages import msg_to_scalars, msg_to_table, time_to_seconds
from conftest import wait_for

NX, NZ = 40, 10


class Collector:
    def __init__(self, node):
        self.lock = threading.Lock()
        self.msgs = {'state': [], 'density': [], 'accel': [], 'diag': []}
        node.create_subscription(Float64MultiArray, '/compactor/state',
                                 lambda m: self._add('state', m), 50)
        node.create_subscription(Image, '/compactor/density', lambda m: self._add('density', m), 10)
        node.create_subscription(Float64MultiArray, '/compactor/drum_acceleration',
                                 lambda m: self._add('accel', m), 50)
        node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self._add('diag', m), 10)

    def _add(self, k, m):
        with self.lock:
            self.msgs[k].append(m)

    def get(self, k):
        with self.lock:
            return list(self.msgs[k])

    def clear(self):
        with self.lock:
            for v in self.msgs.values():
                v.clear()


def set_params(node, client, **params):
    req = SetParameters.Request()
    req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in params.items()]
    fut = client.call_async(req)
    assert wait_for(fut.done, 20.0), 'SetParameters did not answer'
    return fut.result().results


@pytest.fixture
def compactor(node_process, ros_node):
    proc = node_process('compactor_sim', params={
        'grid_nx': NX, 'grid_nz': NZ, 'wall_gap_m': 1.4, 'soft_zone_to_m': 3.0,
        'real_time_factor': 1.0, 'state_rate_hz': 10.0, 'density_rate_hz': 2.0,
        'accel_block_s': 0.1, 'diagnostics_rate_hz': 1.0})
    col = Collector(ros_node)
    client = ros_node.create_client(SetParameters, '/compactor_sim/set_parameters')
    assert client.wait_for_service(timeout_sec=30.0), proc.output()
    # start-up only (the first step publishes at once): 30 s ran out beside the busy
    # first minute of a parallel run (4 workers, a loaded 2-core machine)
    assert wait_for(lambda: len(col.get('diag')) >= 1, 90.0), proc.output()
    return proc, col, client


def test_topics_rates_and_shapes(compactor, ros_node):
    proc, col, _ = compactor
    col.clear()
    assert wait_for(lambda: len(col.get('diag')) >= 3, 30.0), proc.output()
    states = [msg_to_scalars(m) for m in col.get('state')]
    assert set(STATE_FIELDS) <= set(states[-1])
    times = np.array([s['time'] for s in states])
    span = times[-1] - times[0]
    assert span > 1.5
    assert 10.0 * span * 0.7 <= len(states) - 1 <= 10.0 * span * 1.3       # 10 Hz of sim time
    assert np.all(np.diff(times) > 0)
    dens = col.get('density')
    assert 2.0 * span * 0.5 <= len(dens) <= 2.0 * span * 1.5 + 1
    img = dens[-1]
    assert (img.encoding, img.height, img.width, img.step) == ('32FC1', NZ, NX, NX * 4)
    rho = np.frombuffer(bytes(img.data), dtype='<f4').reshape(NZ, NX)
    assert 1400 < rho.min() and rho.max() < 2200
    blocks = [msg_to_table(m, require=ACCEL_COLUMNS, row_label='samples') for m in col.get('accel')]
    assert all(cols == list(ACCEL_COLUMNS) for _, cols in blocks)
    t_acc = np.concatenate([b[:, 0] for b, _ in blocks])
    assert np.all(np.diff(t_acc) > 0)                       # contiguous sample stream
    dt = np.median(np.diff(t_acc))
    assert 1e-4 < dt < 1e-3
    assert abs(blocks[-1][0].shape[0] * dt - 0.1) < 0.02      # 0.1 s blocks
    assert abs(t_acc[-1] - times[-1]) < 0.5                 # same clock as the state
    st = col.get('diag')[-1].status[0]
    assert st.name == 'compactor_sim: compaction' and st.hardware_id == 'compactor_sim'
    assert st.message in ('compacting', 'target reached', 'over-compaction', 'lift-off',
                          'wall limit')
    keys = {kv.key for kv in st.values}
    assert {'mode', 'degree_of_compaction', 'kb_mn_m', 'wall_ppv_mm_s'} <= keys
    assert abs(time_to_seconds(img.header.stamp) - times[-1]) < 1.0


def test_runtime_parameter_change_takes_effect(compactor, ros_node):
    proc, col, client = compactor
    res = set_params(ros_node, client, amplitude_mm=0.6, frequency_hz=40.0)
    assert all(r.successful for r in res), [r.reason for r in res]

    def settled():
        s = col.get('state')
        if not s:
            return False
        v = msg_to_scalars(s[-1])
        return abs(v['amplitude'] - 0.6) < 0.02 and abs(v['frequency'] - 40.0) < 0.3
    # wall-clock bounds only against a hang: a busy machine slows the sim (its ramp takes sim time)
    assert wait_for(settled, 120.0), msg_to_scalars(col.get('state')[-1])
    res = set_params(ros_node, client, smart_mode=True, target_degree_of_compaction=0.93)
    assert all(r.successful for r in res)

    def smart_on():
        d = col.get('diag')
        return d and {kv.key: kv.value for kv in d[-1].status[0].values}['mode'] == 'smart'
    assert wait_for(smart_on, 180.0), proc.output()
    assert wait_for(lambda: msg_to_scalars(col.get('state')[-1])['smart_mode'] == 1.0, 60.0)


def test_bad_parameters_refused_with_reason(compactor, ros_node):
    proc, col, client = compactor
    r = set_params(ros_node, client, amplitude_mm=0.1)[0]
    assert not r.successful and '0.3' in r.reason
    r = set_params(ros_node, client, frequency_hz=80.0)[0]
    assert not r.successful and r.reason
    r = set_params(ros_node, client, grid_nx=99)[0]
    assert not r.successful and 'applied at configure' in r.reason   # scene: at configure
    assert proc.alive()
    n = len(col.get('state'))
    # still running: 0.5 s of sim time at 10 Hz, given a minute since a busy machine (the
    # suite in parallel) can slow the sim far below its real-time factor
    assert wait_for(lambda: len(col.get('state')) > n + 5, 60.0), proc.output()[-2000:]


def test_pause_holds_sim_time_until_raised(compactor, ros_node):
    proc, col, client = compactor
    assert wait_for(lambda: len(col.get('state')) > 3, 20.0)
    before = msg_to_scalars(col.get('state')[-1])['time']
    assert set_params(ros_node, client, pause_at_s=0.0)[0].successful    # hold at once
    time.sleep(1.0)
    held = msg_to_scalars(col.get('state')[-1])['time']
    time.sleep(1.5)
    assert msg_to_scalars(col.get('state')[-1])['time'] == held >= before   # nothing advanced
    assert set_params(ros_node, client, pause_at_s=-1.0)[0].successful
    assert wait_for(lambda: msg_to_scalars(col.get('state')[-1])['time'] > held + 0.5, 60.0)
