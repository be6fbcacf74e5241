"""Issue 28, the rest: no frequency setting, channel name or output path hides a fault or
destroys data. Real node processes over real DDS, fed from this test:

* a band (or baseline_hz) above Nyquist: refused by parameter set and at start when
  sample_rate_hz is given; when the rate is learnt from a 2 kHz stream, WARN with the
  reason from the first block on, counted, never OK, and the analysis goes on;
* a response_channels / input_channel (or a first block's response) the stream does not
  carry: WARN naming the missing and the available channels, not STALE, not OK;
* the recorder refuses to configure onto an existing finished bag (or any file), at
  start and in a lifecycle cleanup/configure cycle; the file stays as it was.
"""
import hashlib
import subprocess

from conftest import executable, wait_for
from hardening_support import StatusWatcher, set_parameters
from lifecycle_msgs.msg import Transition
from test_hardening_stream import NAMES, Stream
from test_node_lifecycle import Lifecycle

from cm_base.messages import table_to_msg

QUICK = {'window_s': 5.0, 'baseline_windows': 3, 'publish_period_s': 0.25,
         'stale_timeout_s': 20.0}
NYQUIST_WORDS = 'band_hz 10-3000 Hz reaches above Nyquist 1000 Hz of the 2000 Hz stream: '


def _one_line_exit(cmd):
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    lines = [ln for ln in (res.stdout + res.stderr).splitlines() if ln.strip()]
    return res.returncode, lines


def test_band_above_nyquist_refused_when_the_rate_is_given(node_process, ros_node):
    diag = node_process('diagnostics', params={'autostart': False},
                        ros_args=['-r', '__node:=is_rate'])
    life = Lifecycle(ros_node, '/is_rate')
    assert life.state() == 'unconfigured', diag.output()
    assert set_parameters(ros_node, 'is_rate', sample_rate_hz=2000.0)[0]
    ok, reason = set_parameters(ros_node, 'is_rate', band_max_hz=3000.0)
    assert not ok and 'band_hz 0-3000 Hz reaches above Nyquist 1000 Hz' in reason, reason
    ok, reason = set_parameters(ros_node, 'is_rate', baseline_hz=[100.0, 1500.0])
    assert not ok and 'baseline_hz 1500 Hz at or above Nyquist 1000 Hz' in reason, reason
    assert set_parameters(ros_node, 'is_rate', band_max_hz=900.0)[0]
    # the other order: a band set first, then a rate that rules it out
    assert set_parameters(ros_node, 'is_rate', sample_rate_hz=0.0)[0]
    assert set_parameters(ros_node, 'is_rate', band_max_hz=3000.0)[0]
    ok, reason = set_parameters(ros_node, 'is_rate', sample_rate_hz=2000.0)
    assert not ok and 'Nyquist 1000 Hz' in reason, reason
    assert life.set(Transition.TRANSITION_CONFIGURE) and life.state() == 'inactive'
    life.close()
    assert diag.alive() and diag.stop() == 0, diag.output()[-3000:]
    # given at start, the node is never made: one line, exit 2
    rc, lines = _one_line_exit([executable('diagnostics'), '--ros-args',
                                '-p', 'autostart:=false', '-p', 'sample_rate_hz:=2000.0',
                                '-p', 'band_min_hz:=10.0', '-p', 'band_max_hz:=3000.0'])
    assert rc == 2 and len(lines) == 1 and NYQUIST_WORDS in lines[0], lines


def test_band_above_nyquist_of_a_learnt_rate_is_warn(node_process, ros_node):
    """Two monitors on one 2 kHz stream: band 10-3000 Hz with the rate learnt, and a
    sample_rate_hz of 4000 Hz (its band 10-1500 Hz valid there) that the stream does
    not have. Both WARN with the reasons from the first block, counted once, never OK;
    their analysis goes on."""
    learnt = StatusWatcher(ros_node, name='is_nyq: modal tracking')
    given = StatusWatcher(ros_node, name='is_given: modal tracking')
    stream = Stream(ros_node, '/is_nyq_in')
    remap = ['-r', 'gearbox/vibration:=/is_nyq_in']
    a = node_process('diagnostics', params={**QUICK, 'band_min_hz': 10.0, 'band_max_hz': 3000.0},
                     ros_args=['-r', '__node:=is_nyq', *remap])
    b = node_process('diagnostics', params={**QUICK, 'sample_rate_hz': 4000.0,
                                            'band_min_hz': 10.0, 'band_max_hz': 1500.0},
                     ros_args=['-r', '__node:=is_given', *remap])
    for w, proc in ((learnt, a), (given, b)):
        assert w.wait(lambda s: s[0] == 'STALE', 60), proc.output()
    assert wait_for(lambda: stream.pub.get_subscription_count() >= 2, 30)

    def analysed():
        return all(w.last() and int(w.last()[2].get('windows_analysed', 0)) >= 3
                   for w in (learnt, given))
    stream.play(20.0, until=analysed)
    assert wait_for(analysed, 30), (learnt.last(), given.last())
    st = learnt.last()
    assert st[0] == 'WARN' and st[1].startswith(NYQUIST_WORDS), st
    assert st[2]['stream_setting_conflict'].startswith(NYQUIST_WORDS)
    assert int(st[2]['stream_setting_conflicts']) == 1
    st = given.last()
    assert st[0] == 'WARN' and st[1].startswith(
        'the stream is at 2000 Hz, sample_rate_hz says 4000 Hz'), st
    assert 'band_hz 10-1500 Hz reaches above Nyquist 1000 Hz' in st[1], st
    assert int(st[2]['stream_setting_conflicts']) == 1
    for w in (learnt, given):    # from the first status with input on: WARN, never OK
        fed = [h for h in w.history if h[0] != 'STALE']
        assert fed and all(h[0] == 'WARN' for h in fed), [h[:2] for h in fed[:3]]
    assert 'settings against the stream: band_hz 10-3000' in a.output()
    for proc in (a, b):
        assert proc.alive() and proc.stop() == 0, proc.output()[-3000:]


def test_missing_channels_are_warn_with_the_available_ones(node_process, ros_node):
    """response_channels and input_channel naming columns the stream lacks, and a block
    lacking a response the first blocks had: WARN naming what is missing and what the
    stream carries (the source is alive: not STALE); good blocks clear it."""
    named = StatusWatcher(ros_node, name='is_named: modal tracking')
    inp = StatusWatcher(ros_node, name='is_inp: modal tracking')
    auto = StatusWatcher(ros_node, name='is_auto: modal tracking')
    stream = Stream(ros_node, '/is_miss_in')
    remap = ['-r', 'gearbox/vibration:=/is_miss_in']
    procs = [node_process('diagnostics', params={**QUICK, 'response_channels': ['a', 'zz']},
                          ros_args=['-r', '__node:=is_named', *remap]),
             node_process('diagnostics', params={**QUICK, 'input_channel': 'torque_x'},
                          ros_args=['-r', '__node:=is_inp', *remap]),
             node_process('diagnostics', params=QUICK,
                          ros_args=['-r', '__node:=is_auto', *remap])]
    for w, proc in zip((named, inp, auto), procs):
        assert w.wait(lambda s: s[0] == 'STALE', 60), proc.output()
    assert wait_for(lambda: stream.pub.get_subscription_count() >= 3, 30)
    carries = 'the stream carries ' + ', '.join(NAMES)
    stream.play(2.0)
    st = named.wait(lambda s: s[0] == 'WARN', 20)
    assert st and st[1].startswith(f'missing channel(s) zz (response_channels); {carries}'), \
        named.last()
    assert int(st[2]['bad_input_missing_channel']) > 0
    st = inp.wait(lambda s: s[0] == 'WARN', 20)
    assert st and st[1].startswith(f'missing channel(s) torque_x (input_channel); {carries}'), \
        inp.last()
    assert auto.wait(lambda s: s[0] == 'OK', 20), auto.last()   # learning: all there
    # blocks without the response 'c' the first blocks had
    for _ in range(20):
        table = stream.take(100)[:, :4]
        stream.pub.publish(table_to_msg(table, NAMES[:4]))
        wait_for(lambda: False, 0.02)
    st = auto.wait(lambda s: s[0] == 'WARN', 20)
    assert st and st[1].startswith('missing channel(s) c (a response of the first block); '
                                   'the stream carries time, input_torque, a, b'), auto.last()
    assert st[2]['missing_channels'] == ('missing channel(s) c (a response of the first '
                                         'block); the stream carries time, input_torque, a, b')
    stream.play(2.0)                               # whole blocks again
    st = auto.wait(lambda s: s[0] == 'OK' and 'missing_channels' not in s[2], 20)
    assert st, auto.last()
    # never STALE while the blocks kept coming (a missing channel is not 'no input')
    for w in (named, inp):
        fed = [h for h in w.history if h[0] == 'WARN']
        assert fed and all(h[0] == 'WARN' for h in w.history[w.history.index(fed[0]):]), \
            [h[:2] for h in w.history[-5:]]
    for proc in procs:
        assert proc.alive() and proc.stop() == 0, proc.output()[-3000:]


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_recorder_never_overwrites_a_finished_bag(node_process, ros_node, tmp_path):
    from std_msgs.msg import String

    from recording.reader import BagReader
    from recording.split_writer import SplitBagWriter
    done = tmp_path / 'done.mcap'
    SplitBagWriter(done).close()           # a finished (empty) recording
    before = _sha(done)
    # at start: one line, the file untouched
    rc, lines = _one_line_exit([executable('recorder'), '--ros-args', '-p', f'output:={done}'])
    assert rc == 2 and len(lines) == 1, lines
    assert f'{done} is a finished recording: not overwritten' in lines[0], lines
    assert _sha(done) == before
    # a lifecycle configure onto it is refused; another output records; a second cycle
    # onto that one (now finished) is refused too
    topic = '/is_rec/chatter'
    pub = ros_node.create_publisher(String, topic, 10)
    rec = node_process('recorder', params={'autostart': False, 'output': str(done),
                                           'topics': [topic], 'poll_period_s': 0.2},
                       ros_args=['-r', '__node:=is_rec'])
    life = Lifecycle(ros_node, '/is_rec')
    assert life.state() == 'unconfigured', rec.output()
    assert not life.set(Transition.TRANSITION_CONFIGURE)
    assert life.state() == 'unconfigured'
    assert wait_for(lambda: 'configure refused' in rec.output()
                    and 'is a finished recording: not overwritten' in rec.output(), 10), \
        rec.output()
    assert _sha(done) == before
    fresh = tmp_path / 'fresh.mcap'
    assert set_parameters(ros_node, 'is_rec', output=str(fresh))[0]
    assert life.set(Transition.TRANSITION_CONFIGURE)
    assert life.set(Transition.TRANSITION_ACTIVATE)
    assert wait_for(lambda: pub.get_subscription_count() >= 1, 30), rec.output()
    for k in range(10):
        pub.publish(String(data=f'm{k}'))
        wait_for(lambda: False, 0.05)
    wait_for(lambda: False, 1.0)
    assert life.set(Transition.TRANSITION_DEACTIVATE)
    assert life.set(Transition.TRANSITION_CLEANUP)
    assert wait_for(lambda: 'recorder: wrote' in rec.output(), 20), rec.output()
    recorded = _sha(fresh)
    assert not life.set(Transition.TRANSITION_CONFIGURE)
    assert life.state() == 'unconfigured'
    assert _sha(fresh) == recorded and _sha(done) == before
    with BagReader(fresh) as bag:
        got = [m.data for _, _, _, m in bag.read()]
    assert got and got == [f'm{k}' for k in range(10 - len(got), 10)], got
    life.close()
    assert rec.alive() and rec.stop() == 0, rec.output()[-3000:]


def test_default_output_takes_the_next_free_name(tmp_path, monkeypatch):
    from recording.recorder_node import default_output
    monkeypatch.chdir(tmp_path)
    first = default_output(1.7e9)
    (tmp_path / 'bags').mkdir()
    (tmp_path / first).write_bytes(b'')
    second = default_output(1.7e9)
    assert second == first[:-5] + '_1.mcap'
    (tmp_path / second[:-5]).mkdir()      # a split bag's folder of that name
    assert default_output(1.7e9) == first[:-5] + '_2.mcap'


def test_split_bag_folder_with_files_is_never_rewritten(tmp_path):
    import pytest

    from recording.errors import BagError
    from recording.split_writer import SplitBagWriter
    SplitBagWriter(tmp_path / 'run', split_size_bytes=5000).close()
    first = tmp_path / 'run' / 'run_0.mcap'
    before = _sha(first)
    with pytest.raises(BagError, match='run_0.mcap is a finished recording: not overwritten'):
        SplitBagWriter(tmp_path / 'run', split_size_bytes=5000)
    assert _sha(first) == before
    (tmp_path / 'empty').mkdir()            # an empty folder holds nothing to lose
    SplitBagWriter(tmp_path / 'empty', split_size_bytes=5000).close()
