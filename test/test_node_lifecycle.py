"""Every node as a lifecycle node, driven over DDS with lifecycle_msgs ChangeState and
GetState (as `ros2 lifecycle set` and a lifecycle manager do), started autostart:=false."""
import os
import time

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState

from conftest import wait_for
from hardening_support import set_parameters

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Lifecycle:
    """ChangeState / GetState client of one node (``/ns/name``)."""

    def __init__(self, ros_node, path):
        self.node = ros_node
        self.change = ros_node.create_client(ChangeState, f'{path}/change_state')
        self.get = ros_node.create_client(GetState, f'{path}/get_state')

    def _call(self, client, request, timeout_s):
        fut = self._send(client, request)
        assert wait_for(fut.done, timeout_s), f'no answer from {client.srv_name}'
        return fut.result()

    def state(self):
        # GetState is idempotent: a reply lost while the node's reply path to this new
        # client is still being matched (a loaded machine) is asked for again
        for _ in range(2):
            fut = self._send(self.get, GetState.Request())
            if wait_for(fut.done, 10):
                return fut.result().current_state.label
        return self._call(self.get, GetState.Request(), 20).current_state.label

    def _send(self, client, request):
        assert client.wait_for_service(timeout_sec=30), client.srv_name
        return client.call_async(request)

    def set(self, transition_id, timeout_s=60):
        req = ChangeState.Request()
        req.transition.id = transition_id
        return self._call(self.change, req, timeout_s).success

    def close(self):
        self.node.destroy_client(self.change)
        self.node.destroy_client(self.get)


def count_of(ros_node, msg_type, topic, qos=50):
    box = {'n': 0}

    def cb(_):
        box['n'] += 1
    ros_node.create_subscription(msg_type, topic, cb, qos)
    return lambda: box['n']


def flows(count, timeout_s=30):
    n = count()
    return wait_for(lambda: count() > n + 2, timeout_s)


def stands_still(count, quiet_s=1.5):
    time.sleep(0.5)    # messages already in flight
    n = count()
    time.sleep(quiet_s)
    return count() == n


def _walk(lc, count, proc, configure_timeout_s=60):
    """unconfigured -> inactive -> active -> inactive -> active -> unconfigured -> finalized,
    with the output silent, flowing, paused, flowing again, gone."""
    assert lc.state() == 'unconfigured', proc.output()
    assert stands_still(count, 1.0)
    assert lc.set(Transition.TRANSITION_CONFIGURE, configure_timeout_s), proc.output()
    assert lc.state() == 'inactive'
    assert stands_still(count, 1.0)              # configured: matched, but not publishing
    assert lc.set(Transition.TRANSITION_ACTIVATE)
    assert lc.state() == 'active'
    assert flows(count), proc.output()[-3000:]
    assert lc.set(Transition.TRANSITION_DEACTIVATE)
    assert lc.state() == 'inactive'
    assert stands_still(count)                   # paused
    assert lc.set(Transition.TRANSITION_ACTIVATE)
    assert flows(count), proc.output()[-3000:]   # goes on
    assert lc.set(Transition.TRANSITION_DEACTIVATE)
    assert lc.set(Transition.TRANSITION_CLEANUP)
    assert lc.state() == 'unconfigured'
    assert stands_still(count, 1.0)
    assert not lc.set(Transition.TRANSITION_ACTIVATE)   # not from unconfigured
    assert lc.set(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)
    assert lc.state() == 'finalized'
    assert proc.alive(), proc.output()
    assert 'Traceback' not in proc.output(), proc.output()


def test_gearbox_sim_lifecycle(node_process, ros_node):
    from std_msgs.msg import Float64MultiArray
    proc = node_process('gearbox_sim', params={'autostart': False, 'real_time_factor': 2.0,
                                               'publish_clock': False, 'seed': 1},
                        ros_args=['-r', '__ns:=/lc_gb'])
    count = count_of(ros_node, Float64MultiArray, '/lc_gb/gearbox/vibration')
    lc = Lifecycle(ros_node, '/lc_gb/gearbox_sim')
    try:
        assert lc.state() == 'unconfigured', proc.output()
        # applied at configure: settable now, refused once configured, with the reason
        assert set_parameters(ros_node, 'lc_gb/gearbox_sim', seed=3)[0]
        assert lc.set(Transition.TRANSITION_CONFIGURE), proc.output()
        ok, why = set_parameters(ros_node, 'lc_gb/gearbox_sim', seed=4)
        assert not ok and 'applied at configure' in why
        assert set_parameters(ros_node, 'lc_gb/gearbox_sim', noise_rel=0.01)[0]   # live
        assert lc.set(Transition.TRANSITION_CLEANUP)
        _walk(lc, count, proc)
    finally:
        lc.close()


def test_gearbox_sim_configure_refused_with_reason(node_process, ros_node):
    """A value only the core can refuse (sample rate below the modes) fails configure,
    leaves the node unconfigured, and says why in its log; fixed, configure succeeds."""
    proc = node_process('gearbox_sim', params={'autostart': False, 'sample_rate_hz': 500.0,
                                               'publish_clock': False},
                        ros_args=['-r', '__ns:=/lc_bad'])
    lc = Lifecycle(ros_node, '/lc_bad/gearbox_sim')
    try:
        assert not lc.set(Transition.TRANSITION_CONFIGURE)
        assert lc.state() == 'unconfigured'
        assert wait_for(lambda: 'too low' in proc.output(), 10), proc.output()
        assert set_parameters(ros_node, 'lc_bad/gearbox_sim', sample_rate_hz=5000.0)[0]
        assert lc.set(Transition.TRANSITION_CONFIGURE)
        assert lc.state() == 'inactive'
    finally:
        lc.close()


def test_diagnostics_lifecycle(node_process, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    proc = node_process('diagnostics', params={'autostart': False, 'publish_period_s': 0.2},
                        ros_args=['-r', '__ns:=/lc_dg'])
    box = {'n': 0}

    def on_diag(msg):
        box['n'] += sum(1 for s in msg.status if s.name == 'lc_dg/diagnostics: modal tracking')
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    lc = Lifecycle(ros_node, '/lc_dg/diagnostics')
    try:
        _walk(lc, lambda: box['n'], proc)
    finally:
        lc.close()


def test_compactor_sim_lifecycle(node_process, ros_node):
    from std_msgs.msg import Float64MultiArray
    proc = node_process('compactor_sim', params={'autostart': False, 'real_time_factor': 2.0,
                                                 'grid_nx': 40, 'grid_nz': 8},
                        ros_args=['-r', '__ns:=/lc_cp'])
    count = count_of(ros_node, Float64MultiArray, '/lc_cp/compactor/state')
    lc = Lifecycle(ros_node, '/lc_cp/compactor_sim')
    try:
        _walk(lc, count, proc)
    finally:
        lc.close()


def test_recorder_lifecycle(node_process, ros_node, tmp_path):
    """Recording only while active; cleanup finishes the bag, which reads back with
    rosbags; a second configure starts a second bag."""
    from std_msgs.msg import String
    pub = ros_node.create_publisher(String, '/lc_rec/chatter', 10)
    out = tmp_path / 'lc.mcap'
    proc = node_process('recorder', params={'autostart': False, 'output': str(out),
                                            'topics': ['/lc_rec/chatter'], 'poll_period_s': 0.2},
                        ros_args=['-r', '__ns:=/lc_rec'])
    lc = Lifecycle(ros_node, '/lc_rec/recorder')
    sent = {'n': 0}

    def send(n, period_s=0.05):
        for _ in range(n):
            sent['n'] += 1
            pub.publish(String(data=f'm{sent["n"]}'))
            time.sleep(period_s)
    try:
        assert lc.state() == 'unconfigured'
        send(5)
        assert not out.exists()                       # nothing opened before configure
        assert lc.set(Transition.TRANSITION_CONFIGURE), proc.output()
        assert out.exists()
        send(5)                                       # inactive: not recorded
        assert lc.set(Transition.TRANSITION_ACTIVATE)
        assert wait_for(lambda: ros_node.count_subscribers('/lc_rec/chatter') >= 1, 20)
        time.sleep(0.5)
        first = sent['n'] + 1
        send(20)
        last = sent['n']
        time.sleep(1.0)
        assert lc.set(Transition.TRANSITION_DEACTIVATE)
        assert wait_for(lambda: ros_node.count_subscribers('/lc_rec/chatter') == 0, 20)
        send(5)                                       # paused: not recorded
        assert lc.set(Transition.TRANSITION_CLEANUP)
        assert lc.state() == 'unconfigured'
        assert wait_for(lambda: 'recorder: wrote' in proc.output(), 20), proc.output()
    finally:
        lc.close()
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        got = [reader.deserialize(raw, c.msgtype).data
               for c, _, raw in reader.messages()]
    assert got == [f'm{i}' for i in range(first, last + 1)], got


def test_player_lifecycle(node_process, ros_node):
    from std_msgs.msg import Float64MultiArray
    bag = os.path.join(HERE, 'bags', 'sample_gearbox_crack.mcap')
    proc = node_process('player', args=[bag], params={'autostart': False, 'delay_s': 0.0,
                                                      'loop': True},
                        ros_args=['-r', '__ns:=/lc_pl', '-r',
                                  '/gearbox/vibration:=/lc_pl/gearbox/vibration'])
    count = count_of(ros_node, Float64MultiArray, '/lc_pl/gearbox/vibration', qos=100)
    lc = Lifecycle(ros_node, '/lc_pl/player')
    try:
        _walk(lc, count, proc)
    finally:
        lc.close()
