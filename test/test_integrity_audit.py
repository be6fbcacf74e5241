"""Issue 28: no parameter, service call or transition hides a fault silently. Real node
processes over real DDS: every guarded change is logged at WARN and shown in the status,
lock_detection refuses changes and resets without the token, deactivate says so in a last
status, and configure refuses what can never work."""
import hashlib
import subprocess
import time

from lifecycle_msgs.msg import Transition
from std_srvs.srv import Trigger

from conftest import executable, wait_for
from hardening_support import StatusWatcher, get_parameter, set_parameters
from test_node_lifecycle import Lifecycle

from condition_monitoring_sim.graph import param_text
from cm_base.remote import call_service, set_remote_parameters

SECRET = 'correct horse battery'
LOCKED = {'lock_detection': True, 'lock_token_sha256': hashlib.sha256(SECRET.encode()).hexdigest()}


def _changes(st):
    return int(st[2].get('changes_total', -1))


def _refusals(st):
    return int(st[2].get('changes_refused_total', -1))


def _start_locked(node_process, ros_node, exe, status_name, params, ros_args):
    """A node started with LOCKED: (process, its status watcher, its first status)."""
    watcher = StatusWatcher(ros_node, name=status_name)
    proc = node_process(exe, params={**params, **LOCKED}, ros_args=ros_args)
    first = watcher.wait(lambda s: 'changes_total' in s[2], 90)
    assert first and first[2]['detection_locked'] == 'true', proc.output()
    return proc, watcher, first


def _seen(watcher, words, since, timeout_s):
    """The first status since ``since`` (monotonic s) whose message starts with ``words``
    (any of them, not only the latest)."""
    return wait_for(lambda: next((h for h in watcher.since(since) if h[1].startswith(words)),
                                 None), timeout_s)


def _atomic(ros_node, path, **values):
    (ok, reason), = set_remote_parameters(ros_node, path, values, atomic=True)
    return ok, reason


def test_threshold_change_and_reset_are_audited(node_process, ros_node):
    watcher = StatusWatcher(ros_node, name='ia_diag: modal tracking')
    diag = node_process('diagnostics', params={'publish_period_s': 0.2},
                        ros_args=['-r', '__node:=ia_diag'])
    first = watcher.wait(lambda s: 'changes_total' in s[2], 60)
    assert first, diag.output()
    assert first[2]['last_change'].startswith('lifecycle activate'), first[2]
    assert first[2]['detection_locked'] == 'false'
    # the case: thresholds raised out of reach, atomically (warn must stay below error)
    assert _atomic(ros_node, 'ia_diag', error_shift_percent=100.0, warn_shift_percent=99.0)[0]
    st = watcher.wait(lambda s: 'warn_shift_percent 0.5 -> 99.0' in s[2]['last_change'], 20)
    assert st, watcher.last()
    assert _changes(st) == _changes(first) + 1
    assert 'error_shift_percent 5.0 -> 100.0' in st[2]['last_change']
    assert float(st[2]['warn_shift_percent']) == 99.0     # the thresholds in effect
    assert float(st[2]['last_change_time_s']) > 1.7e9      # wall time of the change
    assert wait_for(lambda: 'audit: error_shift_percent 5.0 -> 100.0' in diag.output(), 10)
    assert '[WARN]' in next(ln for ln in diag.output().splitlines() if 'audit: error_shift' in ln)
    # setting a value to what it is is no change; a refused one is counted
    assert set_parameters(ros_node, 'ia_diag', warn_shift_percent=99.0)[0]
    assert not set_parameters(ros_node, 'ia_diag', warn_shift_percent=100.0)[0]
    st = watcher.wait(lambda s: _refusals(s) >= 1, 20)
    assert st and _changes(st) == _changes(first) + 1, st
    assert 'below error_shift_percent' in st[2]['last_refusal']
    # unlocked, the service resets and says so in the status (not one INFO line)
    res = call_service(ros_node, Trigger, '/ia_diag/reset_baseline', Trigger.Request())
    assert res.success, res.message
    st = watcher.wait(lambda s: 'reset_baseline (service)' in s[2]['last_change'], 20)
    assert st and _changes(st) == _changes(first) + 2, watcher.last()
    assert diag.alive() and diag.stop() == 0, diag.output()[-3000:]


def test_locked_node_refuses_without_the_token(node_process, ros_node):
    diag, watcher, first = _start_locked(node_process, ros_node, 'diagnostics',
                                         'ia_lock: modal tracking', {'publish_period_s': 0.2},
                                         ['-r', '__node:=ia_lock'])
    # the Trigger service carries no token: refused
    res = call_service(ros_node, Trigger, '/ia_lock/reset_baseline', Trigger.Request())
    assert not res.success and 'locked' in res.message, res.message
    # a threshold or a reset without the token, or with a wrong one: refused with the reason
    for values, words in (({'error_shift_percent': 50.0}, 'same set_parameters_atomically'),
                          ({'reset_baseline': True}, 'same set_parameters_atomically'),
                          ({'error_shift_percent': 50.0, 'unlock_token': 'guess'}, 'wrong'),
                          ({'reset_baseline': True, 'unlock_token': 'guess'}, 'wrong')):
        ok, reason = _atomic(ros_node, 'ia_lock', **values)
        assert not ok and 'locked' in reason and words in reason, (values, reason)
    assert get_parameter(ros_node, 'ia_lock', 'error_shift_percent') == 5.0
    # lock_detection itself cannot be lifted at run time
    ok, reason = set_parameters(ros_node, 'ia_lock', lock_detection=False)
    assert not ok and 'read-only' in reason.lower(), reason
    st = watcher.wait(lambda s: _refusals(s) >= 5, 20)
    assert st and _changes(st) == _changes(first), watcher.last()
    # with the token in the same atomic call: applied, audited, the token never stored
    assert _atomic(ros_node, 'ia_lock', error_shift_percent=50.0, unlock_token=SECRET)[0]
    st = watcher.wait(lambda s: 'error_shift_percent 5.0 -> 50.0 [unlocked by token]'
                      in s[2]['last_change'], 20)
    assert st, watcher.last()
    assert _atomic(ros_node, 'ia_lock', reset_baseline=True, unlock_token=SECRET)[0]
    st = watcher.wait(lambda s: 'reset_baseline (parameter [unlocked by token])'
                      in s[2]['last_change'], 20)
    assert st and _changes(st) == _changes(first) + 2, watcher.last()
    assert get_parameter(ros_node, 'ia_lock', 'unlock_token') == ''
    assert get_parameter(ros_node, 'ia_lock', 'reset_baseline') is False
    assert SECRET not in diag.output()
    assert diag.alive() and diag.stop() == 0, diag.output()[-3000:]


def test_deactivate_publishes_a_last_status(node_process, ros_node):
    watcher = StatusWatcher(ros_node, name='ia_life: modal tracking')
    diag = node_process('diagnostics', params={'publish_period_s': 0.2},
                        ros_args=['-r', '__node:=ia_life'])
    assert watcher.wait(lambda s: s[0] == 'STALE' and 'no input' in s[1], 60), diag.output()
    life = Lifecycle(ros_node, '/ia_life')
    before = time.monotonic()
    assert life.set(Transition.TRANSITION_DEACTIVATE)
    st = _seen(watcher, 'node deactivated', before, 20)
    assert st and st[0] == 'STALE', watcher.last()
    assert '(was STALE: no input yet)' in st[1]
    assert st[2]['last_change'] == 'lifecycle deactivate: active -> inactive'
    n = len(watcher.history)
    assert not wait_for(lambda: len(watcher.history) > n, 1.5)    # then silence
    assert 'audit: lifecycle deactivate' in diag.output()
    assert life.set(Transition.TRANSITION_ACTIVATE)
    assert watcher.wait(lambda s: s[1] == 'no input yet', 20), watcher.last()
    # shutdown from active: the same last word before the publishers go
    before = time.monotonic()
    assert life.set(Transition.TRANSITION_ACTIVE_SHUTDOWN)
    st = _seen(watcher, 'node shut down', before, 20)
    assert st and st[0] == 'STALE', watcher.last()
    assert st[2]['last_change'] == 'lifecycle shutdown: active -> finalized'
    life.close()
    assert diag.alive() and diag.stop() == 0, diag.output()[-3000:]


def test_configure_refuses_impossible_baseline(node_process, ros_node):
    diag = node_process('diagnostics', params={'autostart': False},
                        ros_args=['-r', '__node:=ia_conf'])
    life = Lifecycle(ros_node, '/ia_conf')
    assert life.state() == 'unconfigured', diag.output()
    ok, reason = set_parameters(ros_node, 'ia_conf', baseline_hz=[float('nan'), -1.0])
    assert not ok and 'baseline_hz' in reason and 'nan, -1' in reason, reason
    ok, reason = set_parameters(ros_node, 'ia_conf', method='frf', input_channel='')
    assert not ok and 'measured input' in reason, reason
    assert life.set(Transition.TRANSITION_CONFIGURE) and life.state() == 'inactive'
    life.close()
    assert diag.alive() and diag.stop() == 0, diag.output()[-3000:]
    # given at start, the same values never make a node: one line, exit 2
    cmd = [executable('diagnostics'), '--ros-args', '-p', 'autostart:=false',
           '-p', f"baseline_hz:={param_text([float('nan'), -1.0])}"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    lines = [ln for ln in (res.stdout + res.stderr).splitlines() if ln.strip()]
    assert res.returncode == 2 and len(lines) == 1 and 'baseline_hz' in lines[0], lines


def test_monitor_that_cannot_learn_is_warn(node_process, ros_node):
    """A 1 Hz stream leaves the 10 s window a derived band of 1-0.4 Hz: every window
    fails, and the status is WARN with the reason, never 'learning baseline' OK."""
    import numpy as np
    from std_msgs.msg import Float64MultiArray
    from cm_base.messages import table_to_msg
    watcher = StatusWatcher(ros_node, name='ia_slow: modal tracking')
    pub = ros_node.create_publisher(Float64MultiArray, '/ia_slow_in', 10)
    diag = node_process('diagnostics', params={'publish_period_s': 0.2, 'window_s': 10.0},
                        ros_args=['-r', '__node:=ia_slow', '-r', 'gearbox/vibration:=/ia_slow_in'])
    assert watcher.wait(lambda s: s[0] == 'STALE', 60), diag.output()
    rng = np.random.default_rng(1)
    t0, found = 1.7e9, None
    for k in range(150):             # 5 samples (5 s of stream) every 0.2 s of wall time
        t = t0 + 5.0 * k + np.arange(5.0)
        pub.publish(table_to_msg(np.column_stack([t, rng.standard_normal((5, 2))]),
                                 ['time', 'input_torque', 'sun']))
        st = watcher.last()
        if st is not None and st[0] == 'WARN' and 'cannot learn the baseline' in st[1]:
            found = st
            break
        wait_for(lambda: False, 0.2)
    assert found, (watcher.last(), diag.output()[-3000:])
    assert 'band 1-0.4 Hz is empty' in found[2]['analysis_failing_reason'], found
    assert not any(h[0] == 'OK' for h in watcher.history), watcher.history[-3:]
    assert diag.alive() and diag.stop() == 0, diag.output()[-3000:]


def test_gearbox_fault_change_is_audited_and_lockable(node_process, ros_node):
    gear, watcher, first = _start_locked(
        node_process, ros_node, 'gearbox_sim', 'ia_gb/gearbox_sim: simulation',
        {'real_time_factor': 2.0, 'block_size': 500, 'publish_clock': False},
        ['-r', '__ns:=/ia_gb'])
    assert first[1] == 'streaming; faults: none', (first, gear.output())
    ok, reason = set_parameters(ros_node, 'ia_gb/gearbox_sim', crack_mesh='sun_planet_1')
    assert not ok and 'locked' in reason, reason
    # pacing is not guarded: the scenario runner moves pause_at_s freely
    assert set_parameters(ros_node, 'ia_gb/gearbox_sim', pause_at_s=1e6)[0]
    assert _atomic(ros_node, 'ia_gb/gearbox_sim', crack_mesh='sun_planet_1', crack_depth=0.3,
                   unlock_token=SECRET)[0]
    st = watcher.wait(lambda s: "crack_mesh '' -> 'sun_planet_1'" in s[2]['last_change'], 20)
    assert st, watcher.last()
    assert 'crack_depth' in st[2]['last_change'] and _changes(st) == _changes(first) + 1
    assert _refusals(st) == 1 and 'faults: crack on a planet tooth at sun_planet_1' in st[1]
    assert 'changed: crack_mesh' in st[1]
    assert "audit: crack_mesh '' -> 'sun_planet_1'" in gear.output()
    assert gear.alive() and gear.stop() == 0, gear.output()[-3000:]


def test_audit_task_counts_and_names_a_recent_change():
    from cm_base.status import RECENT_CHANGE_S, AuditLog, AuditTask, Level, Status
    now = [1000.0]
    log = AuditLog(clock=lambda: now[0])
    log.change('lifecycle activate: inactive -> active', noted=False)
    st = Status()
    st.summary(Level.OK, 'modes at baseline')
    AuditTask(log, lambda: False).run(st)
    assert st.message == 'modes at baseline' and st.values['changes_total'] == 1
    log.change('warn_shift_percent 0.5 -> 99.0')
    log.refusal('reset_baseline (service): locked')
    st = Status()
    st.summary(Level.OK, 'modes at baseline')
    AuditTask(log, lambda: True).run(st)
    assert st.message == 'modes at baseline; changed: warn_shift_percent 0.5 -> 99.0'
    assert (st.values['changes_total'], st.values['changes_refused_total']) == (2, 1)
    assert st.values['last_change_time_s'] == 1000.0 and st.values['detection_locked'] is True
    now[0] += RECENT_CHANGE_S + 1.0      # old news: in the values only
    st = Status()
    st.summary(Level.OK, 'modes at baseline')
    AuditTask(log).run(st)
    assert st.message == 'modes at baseline' and 'detection_locked' not in st.values


def test_lock_token_and_table_rules():
    import pytest
    from cm_base.params import ParameterError, check_lock, token_matches
    from diagnostics.node_params import TABLE
    digest = hashlib.sha256(b'abc').hexdigest()
    assert token_matches('abc', digest) and token_matches('abc', digest.upper())
    assert not token_matches('abd', digest) and not token_matches('', digest)
    assert not token_matches('abc', '')             # no digest: nothing unlocks
    with pytest.raises(ParameterError, match='64 hex'):
        check_lock({'lock_token_sha256': 'abc'})
    good = TABLE.defaults()
    good.update(response_channels=None, joint_names=None, baseline_hz=[120.0, 300.0])
    TABLE.validate(good)
    for bad, words in (({'baseline_hz': [120.0, float('inf')]}, 'baseline_hz'),
                       ({'baseline_hz': [0.0]}, 'baseline_hz'),
                       ({'method': 'frf', 'input_channel': ' , '}, 'measured input')):
        with pytest.raises(ParameterError, match=words):
            TABLE.validate({**good, **bad})


def test_compactor_run_change_is_audited_and_lockable(node_process, ros_node):
    comp, watcher, first = _start_locked(node_process, ros_node, 'compactor_sim',
                                         'ia_cp/compactor_sim: compaction',
                                         {'real_time_factor': 2.0}, ['-r', '__ns:=/ia_cp'])
    ok, reason = set_parameters(ros_node, 'ia_cp/compactor_sim', frequency_hz=35.0)
    assert not ok and 'locked' in reason, reason
    assert set_parameters(ros_node, 'ia_cp/compactor_sim', state_rate_hz=5.0)[0]   # not guarded
    assert _atomic(ros_node, 'ia_cp/compactor_sim', frequency_hz=35.0, unlock_token=SECRET)[0]
    st = watcher.wait(lambda s: 'frequency_hz' in s[2]['last_change'], 30)
    assert st and 'frequency_hz 30.0 -> 35.0 [unlocked by token]' == st[2]['last_change'], st
    assert _changes(st) == _changes(first) + 1 and _refusals(st) == 1, st
    assert comp.alive() and comp.stop() == 0, comp.output()[-3000:]
