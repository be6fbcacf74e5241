"""Statuses built from tasks (cm_base.status): one level enum with the
DiagnosticStatus bytes, values that read back exactly, one status per task named
'<ns>/<node>: <task>' with the node's hardware_id, the node's overall status merged
from them, names from the node's namespace (two compactors in namespaces do not
collide)."""
import math

from diagnostic_msgs.msg import DiagnosticStatus

from conftest import wait_for
from cm_base.messages import level_name, make_status
from cm_base.status import (BadInputTask, InputRateTask, Level, Status, merge_statuses,
                            merge_tasks, status_name_of, status_node)


def test_levels_are_the_diagnostic_status_bytes():
    for level in Level:
        st = make_status('n: x', 'hw', level, '', {})
        assert st.level == getattr(DiagnosticStatus, level.name)
        assert level_name(st.level) == level.name
    assert make_status('n: x', 'hw', 'WARN', '', {}).level == DiagnosticStatus.WARN


def test_values_read_back_exactly():
    epoch_time = 1797166010.363297
    st = make_status('n: x', 'hw', Level.OK, '', {'level_since_s': epoch_time, 'n': 8,
                                                  'nan': float('nan'), 'new': True})
    kv = {v.key: v.value for v in st.values}
    assert float(kv['level_since_s']) == epoch_time           # no %.6g: microseconds kept
    assert kv['n'] == '8' and kv['new'] == 'true' and math.isnan(float(kv['nan']))


def test_worst_level_wins_equal_levels_join():
    st = Status()
    st.summary(Level.OK, 'modes at baseline')
    st.summary(Level.WARN, 'blind: constant channel')
    st.summary(Level.OK, 'ignored')
    st.summary(Level.WARN, 'second')
    assert (st.level, st.message) == (Level.WARN, 'blind: constant channel; second')
    st.summary(Level.STALE, 'no input for 3.0 s')
    assert (st.level, st.message) == (Level.STALE, 'no input for 3.0 s')


def test_input_rate_task_rate_and_staleness():
    now = [100.0]
    task = InputRateTask(lambda: 3.0, window_s=5.0, clock=lambda: now[0])
    st = Status()
    task.run(st)
    assert st.level == Level.STALE and st.message == 'no input yet'
    for _ in range(21):              # 20 intervals of 0.1 s: 10 blocks/s
        task.tick(100)
        now[0] += 0.1
    st = Status()
    task.run(st)
    assert st.level == Level.OK and abs(st.values['blocks_per_s'] - 10.0) < 1e-9
    now[0] += 3.5
    st = Status()
    task.run(st)
    assert st.level == Level.STALE and 'no input for 3.' in st.message


def test_bad_input_task_counts_by_reason():
    import threading

    class Counter:
        lock = threading.Lock()
        counts = {'layout': 2, 'non_finite': 1}
    st = Status()
    st.summary(Level.OK, 'modes at baseline')
    BadInputTask(Counter(), always=('layout', 'empty_block')).run(st)
    assert st.values['bad_input_total'] == 3 and st.values['bad_input_empty_block'] == 0
    assert st.values['bad_input_non_finite'] == 1
    assert st.message == 'modes at baseline; 3 bad input message(s) skipped'


def test_status_names_follow_the_node_path():
    assert status_name_of('/site2/compactor_sim', 'compaction') == 'site2/compactor_sim: compaction'
    assert status_name_of('diagnostics', 'modal tracking') == 'diagnostics: modal tracking'
    assert status_node('gb2/diagnostics: sensor health') == 'gb2/diagnostics'


def test_node_status_merged_from_its_tasks():
    """The worst level with its messages, then the annotating tasks' words (not when
    STALE); their own levels never count; every task's values kept."""
    parts = [('modal tracking', 'WARN', 'shift 3.1 %', {'mode_1_hz': 150.0}),
             ('sensor health', b'\x01', 'sensor x2: constant 0 at 60.0 s', {}),
             ('analysis load', 0, '', {'analysis_backlog_s': 0.0}),
             ('input rate', Level.OK, '', {'blocks_per_s': 2.0}),
             ('bad input', 'OK', '3 bad input message(s) skipped', {'bad_input_total': 3}),
             ('audit', 'STALE', 'changed: warn_shift_percent 0.5 -> 99.0', {})]
    st = merge_tasks(parts)
    assert st.level == Level.WARN
    assert st.message == 'shift 3.1 %; sensor x2: constant 0 at 60.0 s; 3 bad input ' \
        'message(s) skipped', st.message     # a STALE annotation (node deactivated): left out
    assert st.values == {'mode_1_hz': 150.0, 'analysis_backlog_s': 0.0, 'blocks_per_s': 2.0,
                         'bad_input_total': 3}
    parts[3] = ('input rate', 'STALE', 'no input for 4.0 s', {})
    st = merge_tasks(parts)
    assert (st.level, st.message) == (Level.STALE, 'no input for 4.0 s')
    parts[0] = ('bad input', 'ERROR', 'not a level source', {})
    assert merge_tasks(parts[:1]).level == Level.OK


def test_statuses_grouped_by_node():
    a = make_status('gb1/diagnostics: modal tracking', 'gb1', 'ERROR', 'crack', {'k': 1})
    b = make_status('gb1/diagnostics: input rate', 'gb1', 'OK', '', {'blocks_per_s': 2.0})
    c = make_status('gb2/diagnostics: modal tracking', 'gb2', 'OK', 'modes at baseline', {})
    merged = merge_statuses([a, b, c])
    assert sorted(merged) == ['gb1/diagnostics', 'gb2/diagnostics']
    assert (merged['gb1/diagnostics'].level, merged['gb1/diagnostics'].message) == \
        (Level.ERROR, 'crack')
    assert merged['gb1/diagnostics'].values == {'k': '1', 'blocks_per_s': '2.0'}
    assert merged['gb2/diagnostics'].level == Level.OK


def test_diagnostics_node_has_one_status_per_task(rclpy_context):
    """In-process: each task its own status, named after the node, one hardware_id;
    before any input only the input rate is STALE, and so is the node."""
    from diagnostics.node import DiagnosticsNode
    node = DiagnosticsNode()
    try:
        node.autostart()
        sts = node.updater.statuses()
        summary = node.status()
    finally:
        node.close()
    by_name = {s.name: s for s in sts}
    assert list(by_name) == [f'diagnostics: {t}' for t in (
        'modal tracking', 'sensor health', 'analysis load', 'input rate', 'bad input', 'audit')]
    assert {s.hardware_id for s in sts} == {'diagnostics'}
    levels = {s.name.split(': ')[1]: level_name(s.level) for s in sts}
    assert levels == {'modal tracking': 'OK', 'sensor health': 'OK', 'analysis load': 'OK',
                      'input rate': 'STALE', 'bad input': 'OK', 'audit': 'OK'}, levels
    assert by_name['diagnostics: modal tracking'].message.startswith('learning baseline')
    keys = {s.name: {v.key for v in s.values} for s in sts}
    assert 'windows_analysed' in keys['diagnostics: modal tracking']
    assert 'blocks_per_s' in keys['diagnostics: input rate']
    assert 'changes_total' in keys['diagnostics: audit']
    assert not keys['diagnostics: modal tracking'] & keys['diagnostics: audit']
    assert level_name(summary.level) == 'STALE' and summary.message == 'no input yet'
    assert summary.name == 'diagnostics'


def test_two_compactors_in_namespaces_do_not_collide(node_process, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    seen = {}

    def on_diag(msg):
        for s in msg.status:
            seen[s.name] = s.hardware_id
    ros_node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    params = {'real_time_factor': 5.0, 'grid_nx': 40, 'grid_nz': 8}
    a = node_process('compactor_sim', params=params, ros_args=['-r', '__ns:=/site1'])
    b = node_process('compactor_sim', params=params, ros_args=['-r', '__ns:=/site2'])
    want = {'site1/compactor_sim: compaction': 'site1',
            'site2/compactor_sim: compaction': 'site2',
            'site1/compactor_sim: audit': 'site1', 'site2/compactor_sim: audit': 'site2'}
    assert wait_for(lambda: all(k in seen for k in want), 60), (seen, a.output()[-2000:],
                                                                 b.output()[-2000:])
    assert {k: seen[k] for k in want} == want
