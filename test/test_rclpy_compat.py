"""The rclpy internals cm_base.rclpy_compat relies on are there, as it uses them: this
fails loudly (naming what changed) on an rclpy that moved them, before a node or a host
misbehaves."""
import subprocess
import sys
import warnings

import pytest

from conftest import wait_for


def test_the_installed_rclpy_is_a_checked_one_with_every_internal_used():
    from cm_base import rclpy_compat
    version = rclpy_compat.rclpy_version()
    assert version in rclpy_compat.CHECKED_VERSIONS, (
        f'rclpy {version} is not one cm_base/rclpy_compat.py was checked on '
        f'{rclpy_compat.CHECKED_VERSIONS}: read its internals again, then add the version')
    assert rclpy_compat.internals_problems() == []


def test_no_other_module_reaches_into_rclpy():
    """The adapter is the only place: no private rclpy name or module elsewhere."""
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[1]
    used = ('_wait_for_ready_callbacks', '_take_subscription', '_callback_type',
            '_service_change_state', 'implementation_singleton', '.event_handlers')
    offenders = [f'{p.relative_to(root)}: {name}'
                 for pkg in ('cm_base', 'gearbox_sim', 'compactor_sim', 'diagnostics',
                             'recording', 'condition_monitoring_sim')
                 for p in (root / pkg).rglob('*.py') if p.name != 'rclpy_compat.py'
                 for name in used if name in p.read_text()]
    assert offenders == []


def test_a_changed_internal_is_reported_by_name(monkeypatch):
    from rclpy.executors import Executor
    from cm_base import rclpy_compat

    def take(self, subscription, extra):
        return None
    monkeypatch.setattr(Executor, '_take_subscription', take)
    assert rclpy_compat.internals_problems() == [
        'Executor._take_subscription(sub) is gone or changed']
    with pytest.raises(rclpy_compat.RclpyInternalsError,
                       match=r'no object\._service_change_state .*checked on rclpy 7'):
        rclpy_compat.answer_invalid_transitions(object(), print)


def test_another_rclpy_version_warns_once_at_import():
    """A fresh interpreter that sees another rclpy version warns with what it checked."""
    code = ('import importlib.metadata as m, warnings\n'
            'real = m.version\n'
            'm.version = lambda d: "99.0.0" if d in ("ros-rclpy", "rclpy") else real(d)\n'
            'with warnings.catch_warnings(record=True) as w:\n'
            '    warnings.simplefilter("always")\n'
            '    import cm_base.rclpy_compat\n'
            'print([str(x.message) for x in w if x.category.__name__ == '
            '"RclpyVersionWarning"])\n')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert 'rclpy 99.0.0: cm_base.rclpy_compat was checked on rclpy 7' in out, out
    assert 'the internals it uses are all there' in out, out
    from cm_base import rclpy_compat
    with warnings.catch_warnings():
        warnings.simplefilter('error')       # the checked version: no warning
        rclpy_compat._check_on_import()


def test_live_entities_hold_the_internals_as_used(rclpy_context):
    """On real entities: the subscription's callback kind, its handle's take_message
    (None when empty, (message, info) after a publish), a publisher's event handlers,
    the lifecycle node's ChangeState service, and RCLError as rclpy raises it."""
    import rclpy
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    from rclpy.lifecycle import LifecycleNode
    from rclpy.qos import QoSProfile
    from rclpy.subscription import Subscription
    from std_msgs.msg import Int32
    from cm_base import rclpy_compat
    node = LifecycleNode('rclpy_compat_test')
    try:
        plain = node.create_subscription(Int32, 'compat', lambda m: None, QoSProfile(depth=5))
        info = node.create_subscription(Int32, 'compat', lambda m, i: None, QoSProfile(depth=5))
        assert plain._callback_type is Subscription.CallbackType.MessageOnly
        assert info._callback_type is Subscription.CallbackType.WithMessageInfo
        pub = node.create_publisher(Int32, 'compat', QoSProfile(depth=5))
        assert isinstance(pub.event_handlers, list) and pub.event_handlers
        with plain.handle:
            assert plain.handle.take_message(plain.msg_type, plain.raw) is None
        assert wait_for(lambda: pub.get_subscription_count() == 2, 10)
        pub.publish(Int32(data=7))

        def take():
            with plain.handle:
                return plain.handle.take_message(plain.msg_type, plain.raw)
        got = []
        assert wait_for(lambda: got.append(take()) or got[-1] is not None, 10)
        msg, msg_info = got[-1]
        assert msg.data == 7 and 'source_timestamp' in msg_info
        rclpy_compat.drop_qos_event_handlers(node, pub)
        assert pub.event_handlers == []
        # an invalid transition: rclpy raises RCLError, the wrapped service answers false
        refused = []
        rclpy_compat.answer_invalid_transitions(node, refused.append)
        request = ChangeState.Request()
        request.transition.id = Transition.TRANSITION_ACTIVATE   # while unconfigured
        response = node._service_change_state.callback(request, ChangeState.Response())
        assert response.success is False
        assert len(refused) == 1 and isinstance(refused[0], rclpy_compat.RCLError)
    finally:
        node.destroy_node()
    assert rclpy.ok()
