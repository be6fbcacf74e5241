"""node_host: several nodes in one process, each still a node of its own over real DDS.

One host process holds two gearbox + diagnostics pairs (gb1, gb2) and a third gearbox
whose -p value is out of range, and a fourth started autostart:=false. Each hosted node
must keep its own name, namespace, parameters, services and lifecycle state, its own
/diagnostics status name and hardware_id; the bad member is reported by name and the
others run on.
"""
import json
import os

import pytest

from condition_monitoring_sim.node_host import MemberError, member_path, read_members
from cm_base.remote import set_remote_parameters
from conftest import wait_for


def _member(exe, ns, **params):
    args = ['-r', f'__node:={exe}', '-r', f'__ns:=/{ns}']
    for k, v in params.items():
        args += ['-p', f'{k}:={v}']
    return {'executable': exe, 'ros_args': args}


def _get_parameter(node, target, name, timeout_s=20.0):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    from cm_base.remote import call_service
    res = call_service(node, GetParameters, f'{target}/get_parameters',
                       GetParameters.Request(names=[name]), timeout_s)
    return parameter_value_to_python(res.values[0])


def test_members_file_is_checked(tmp_path):
    bad = tmp_path / 'bad.json'
    bad.write_text(json.dumps([{'executable': 'recorder', 'ros_args': []}]))
    with pytest.raises(MemberError, match='recorder.*cannot be hosted'):
        read_members(str(bad))
    bad.write_text('[]')
    with pytest.raises(MemberError, match='non-empty'):
        read_members(str(bad))
    bad.write_text('{not json')
    with pytest.raises(MemberError, match='bad.json'):
        read_members(str(bad))
    assert member_path(['-r', '__node:=diagnostics', '-r', '__ns:=/gb3']) == '/gb3/diagnostics'


def test_cli_refuses_a_bad_members_file_in_one_line(tmp_path, node_process):
    bad = tmp_path / 'bad.json'
    bad.write_text(json.dumps([{'executable': 'player'}]))
    p = node_process('node_host', args=['--nodes', str(bad)])
    assert p.proc.wait(30) == 2
    lines = [ln for ln in p.output().splitlines() if ln.strip()]
    assert lines == [lines[0]] and lines[0].startswith('node_host: error:') and 'player' in lines[0]


@pytest.mark.parametrize('executor', ['events', 'batching'])
def test_hosted_nodes_keep_their_own_names_parameters_and_status(tmp_path, node_process,
                                                                  ros_node, executor):
    from diagnostic_msgs.msg import DiagnosticArray
    members = [
        _member('gearbox_sim', 'gb1', seed=1, block_size=250, publish_clock='false'),
        _member('diagnostics', 'gb1', hardware_id='gearbox_1', window_s=2.0),
        _member('gearbox_sim', 'gb2', seed=2, block_size=250, publish_clock='false'),
        _member('diagnostics', 'gb2', hardware_id='gearbox_2', window_s=2.0),
        _member('gearbox_sim', 'gb3', sample_rate_hz=-5.0),   # out of range: refused
        _member('gearbox_sim', 'gb4', seed=4, autostart='false'),   # for a lifecycle manager
    ]
    path = tmp_path / 'members.json'
    path.write_text(json.dumps(members))
    statuses = {}
    ros_node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: statuses.update({s.name: s.hardware_id for s in m.status}), 50)
    host = node_process('node_host', args=['--nodes', str(path), '--executor', executor])

    def up():
        out = host.output()
        return 'member(s) up' in out and out
    out = wait_for(up, 90)
    assert out, host.output()[-3000:]
    assert 'member /gb1/gearbox_sim: up' in out and 'member /gb2/diagnostics: up' in out
    failed = [ln for ln in out.splitlines() if ln.startswith('member /gb3/gearbox_sim: FAILED')]
    assert failed and 'sample_rate_hz' in failed[0], out[-3000:]
    assert '5 of 6 member(s) up' in out

    # own parameters, reached through each node's own services
    assert _get_parameter(ros_node, '/gb1/gearbox_sim', 'seed') == 1
    assert _get_parameter(ros_node, '/gb2/gearbox_sim', 'seed') == 2
    assert _get_parameter(ros_node, '/gb2/diagnostics', 'hardware_id') == 'gearbox_2'
    [(ok, reason)] = set_remote_parameters(ros_node, '/gb1/gearbox_sim',
                                           {'noise_rel': 0.01})
    assert ok, reason
    assert _get_parameter(ros_node, '/gb1/gearbox_sim', 'noise_rel') == pytest.approx(0.01)
    assert _get_parameter(ros_node, '/gb2/gearbox_sim', 'noise_rel') != pytest.approx(0.01)

    # own /diagnostics status: distinct names from the node path, their own hardware_id
    want = {'gb1/diagnostics: modal tracking': 'gearbox_1',
            'gb2/diagnostics: modal tracking': 'gearbox_2'}
    assert wait_for(lambda: all(k in statuses for k in want), 60), statuses
    assert {k: statuses[k] for k in want} == want
    # a hosted member is a lifecycle node of its own: gb4 waits unconfigured, the others run
    from lifecycle_msgs.msg import Transition
    from std_msgs.msg import Float64MultiArray
    from test_node_lifecycle import Lifecycle, count_of, flows
    gb4, gb1 = Lifecycle(ros_node, '/gb4/gearbox_sim'), Lifecycle(ros_node, '/gb1/gearbox_sim')
    blocks = count_of(ros_node, Float64MultiArray, '/gb4/gearbox/vibration')
    assert gb4.state() == 'unconfigured' and gb1.state() == 'active'
    assert gb4.set(Transition.TRANSITION_CONFIGURE) and gb4.state() == 'inactive'
    assert gb4.set(Transition.TRANSITION_ACTIVATE) and gb4.state() == 'active'
    assert flows(blocks), 'gb4 does not stream once activated'
    assert gb1.set(Transition.TRANSITION_DEACTIVATE) and gb1.state() == 'inactive'
    assert gb4.state() == 'active'
    gb4.close()
    gb1.close()
    assert host.alive()
    assert host.stop(timeout_s=20) == 1   # not every member came up


def test_hosted_publishers_go_without_qos_event_handlers_through_a_lifecycle(rclpy_context):
    """In a host (NodeResources.publisher_qos_events False) no publisher carries rclpy's QoS event
    handlers, rclpy's own /parameter_events included, so the executor's waits hold no
    waitables for them; the subscriptions keep theirs (the reader warns of a mismatch).
    Cleanup destroys the quiet publishers, and a new configure streams again, on the
    host's executor (rclpy's EventsExecutor, spun as node_host spins it)."""
    import threading
    from cm_base.executors import events_executor, events_spin
    from rclpy.lifecycle import TransitionCallbackReturn
    from std_msgs.msg import Float64MultiArray
    from cm_base.node_utils import NodeResources
    from diagnostics.node import DiagnosticsNode
    from gearbox_sim.node import GearboxSimNode
    def args(ns):
        return ['--ros-args', '-r', f'__ns:=/{ns}', '-p', 'block_size:=250',
                '-p', 'publish_clock:=false']
    plain = GearboxSimNode(cli_args=args('plain'))
    plain.autostart()
    # rclpy's default: two handlers (incompatible QoS, incompatible type) per publisher
    assert all(len(p.event_handlers) == 2 for p in plain.publishers)
    assert len(list(plain.waitables)) == 2 * len(list(plain.publishers)) >= 8
    quiet = NodeResources(publisher_qos_events=False)
    gb = GearboxSimNode(cli_args=args('quiet'), resources=quiet)
    diag = DiagnosticsNode(cli_args=['--ros-args', '-r', '__ns:=/quiet'], resources=quiet)
    executor = events_executor()
    got = []
    try:
        for node in (gb, diag):
            node.autostart()
            executor.add_node(node)
        reader = diag.create_subscription(Float64MultiArray, 'gearbox/vibration',
                                          lambda m: got.append(1), 100)
        threading.Thread(target=events_spin, args=(executor,), daemon=True).start()
        for node in (gb, diag):
            assert len(list(node.publishers)) >= 4
            assert all(p.event_handlers == [] for p in node.publishers)
        [sub] = [s for s in diag.subscriptions if s is not reader]
        assert len(sub.event_handlers) == 2
        assert len(list(diag.waitables)) == 4 and list(gb.waitables) == []   # two readers
        assert wait_for(lambda: len(got) >= 3, 20), 'no blocks from the hosted gearbox'
        assert gb.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        assert gb.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        assert [p.topic_name for p in gb.publishers] == ['/parameter_events']
        n = len(got)
        gb.autostart()
        assert all(p.event_handlers == [] for p in gb.publishers)
        assert wait_for(lambda: len(got) >= n + 3, 20), 'no blocks after cleanup + configure'
    finally:
        executor.shutdown()
        for node in (gb, diag, plain):   # the context is the fixture's to shut down
            node.close()
            node.destroy_node()


@pytest.mark.parametrize('with_info', [False, True])
def test_host_executor_hands_over_every_queued_message_in_one_wait(rclpy_context, with_info):
    """rclpy takes one message per subscription per wait; the host's executor takes all
    that wait (up to DRAIN_MAX), in order, so a batched wait does not cap a stream's rate."""
    import rclpy
    from rclpy.qos import QoSProfile
    from std_msgs.msg import Int32
    from cm_base.executors import DRAIN_MAX, batching_executor
    node = rclpy.create_node('drain_test')
    got = []
    cb = (lambda m, info: got.append((m.data, 'source_timestamp' in info))) if with_info \
        else (lambda m: got.append((m.data, None)))
    node.create_subscription(Int32, 'drain', cb, QoSProfile(depth=500))
    pub = node.create_publisher(Int32, 'drain', QoSProfile(depth=500))
    executor = batching_executor(0.0)
    executor.add_node(node)
    try:
        assert wait_for(lambda: pub.get_subscription_count() == 1, 10)
        n = 60
        for k in range(n):
            pub.publish(Int32(data=k))
        calls = 0
        while len(got) < n and calls < 3 * n:
            executor.spin_once(timeout_sec=0.5)
            calls += 1
        # one message per wait would need n spin_once calls; drained, a handful
        assert [d for d, _ in got] == list(range(n)), got
        assert calls <= 10 and DRAIN_MAX >= n, calls
        if with_info:
            assert all(has for _, has in got)
    finally:
        executor.shutdown()
        node.destroy_node()


def test_host_profile_replaces_the_packages_own_but_never_the_users(monkeypatch):
    """node_host publishes synchronously (rosenv.DDS_PROFILE_HOST): it takes its profile
    over the package's default one inherited from the runner, not over a user's file."""
    from cm_base import rosenv
    for k in rosenv._USER_DDS_CONFIG:
        monkeypatch.delenv(k, raising=False)
    assert rosenv.ensure_dds_profile() is True                  # the runner: the default
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == rosenv.DDS_PROFILE
    assert rosenv.ensure_dds_profile(rosenv.DDS_PROFILE_HOST) is True   # its node_host child
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == rosenv.DDS_PROFILE_HOST
    with open(rosenv.DDS_PROFILE_HOST) as f:
        assert '<kind>SYNCHRONOUS</kind>' in f.read()
    monkeypatch.setenv('FASTRTPS_DEFAULT_PROFILES_FILE', '/etc/my_fastdds.xml')
    assert rosenv.ensure_dds_profile(rosenv.DDS_PROFILE_HOST) is False
    assert os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == '/etc/my_fastdds.xml'


_FAULTS = '''
import resource, sys, threading, numpy as np
from cm_base.node_utils import tune_allocator
if sys.argv[1] == '1' and not tune_allocator():
    print('untunable'); sys.exit(0)
out = []
def work():   # an analysis thread's pattern: a few temporaries of 0.16-3.2 MB at a time
    rng = np.random.default_rng(0)
    r0 = resource.getrusage(resource.RUSAGE_THREAD).ru_minflt
    for _ in range(200):
        keep = [np.ones(int(n)) for n in rng.integers(20000, 400000, 4)]
        del keep
    out.append(resource.getrusage(resource.RUSAGE_THREAD).ru_minflt - r0)
t = threading.Thread(target=work); t.start(); t.join(); print(out[0])
'''


def test_hosts_and_nodes_keep_freed_memory_instead_of_faulting_it_back():
    """node_host and every node's main call tune_allocator: a thread that is not the main
    one then reuses freed temporaries instead of returning them to the kernel and
    faulting fresh zeroed pages back in (an analysis thread in a 25-pair host: 18 000
    faults/s). Measured in fresh processes: 222 000 faults untuned, 2 700 tuned."""
    import subprocess
    import sys
    faults = []
    for tuned in ('0', '1'):
        out = subprocess.run([sys.executable, '-c', _FAULTS, tuned], capture_output=True,
                             text=True, timeout=120, check=True).stdout.strip()
        if out == 'untunable':
            pytest.skip('no glibc mallopt here')
        faults.append(int(out))
    untuned, tuned = faults
    assert tuned < 20000 and tuned * 10 < untuned, faults
