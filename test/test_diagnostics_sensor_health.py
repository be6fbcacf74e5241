"""Sensor health (issue 29 items 1, 2, 4): a faulty sensor is named, set aside and never
read as damage.

An independent 6-mass chain built with scipy (test/chain_support.py: exact discrete
state space, white forces on every mass), 100 Hz, output-only, six displacement
channels. Each fault is injected on one channel (ch3) from FAULT_S[0] to FAULT_S[1]:
dropout, a constant value, gain x0.1 and x10, clipping at 50 % of the channel's peak,
1 % spikes, 0.5 % NaN, hum (a 15.3 Hz line). Counted: health blocks (or windows) that
name the fault, out of those after the fault had time to show (DETECT_S); channels
named that are healthy; windows claiming a stiffness change. A real stiffness loss
during a sensor fault must still raise. One test runs the real node over DDS.
"""
import time

import numpy as np
import pytest
from chain_support import chain, simulate_chain
from conftest import wait_for
from hardening_support import StatusWatcher

from cm_base.messages import table_to_msg
from diagnostics.detector import OK
from diagnostics.monitor import ModalMonitor, MonitorConfig
from diagnostics.record import condition_record, dropped_before, feed_record
from diagnostics.frf import CrossSpectrumAccumulator
from diagnostics.sensor_health import EVIDENCE_S, SensorHealth, _row_median
from diagnostics.stream import fill_channel_gaps
from diagnostics.synthetic import inject_sensor_fault

FS = 100.0
N_CH = 6
K_N_M = 6e3                  # springs: modes 3.0-23.9 Hz, inside the derived band
CH = 3                       # the faulty channel
FAULT_S = (60.0, 140.0)
DURATION_S = 160.0
BLOCK = 50                   # fed in 0.5 s blocks, as a JointState node batches them
DETECT_S = 5.0               # allowed to name a fault (rare events need a few seconds)
NAMES = [f'ch{i}' for i in range(N_CH)]
KINDS = {'dropout': 'dropout', 'constant': 'constant', 'gain x0.1': 'gain step',
         'gain x10': 'gain step', 'clipping': 'clipping', 'spikes': 'spikes',
         'hum': 'hum', 'nan': 'missing'}


@pytest.fixture(scope='module')
def record():
    """(times (n,) s, displacements (n, 6), the chain's (M, K, C))."""
    M, K, C, _ = chain(N_CH, K_N_M)
    _, y = simulate_chain(M, K, C, FS, DURATION_S, seed=7)
    return np.arange(len(y)) / FS, y, (M, K, C)


def inject(t, y, kind):
    """``y`` with fault ``kind`` on channel CH over FAULT_S (NaN left as NaN)."""
    return inject_sensor_fault(t, y, CH, kind, FAULT_S)


def health_run(t, y, t0_s=0.0):
    """Feed SensorHealth as the monitor does (a NaN a gap of its channel: bridged,
    counted as missing), times from ``t0_s``; returns [(block end time s, {channel:
    kind})] and the SensorHealth."""
    keep, _ = condition_record(t, y, NAMES)
    missing = dropped_before(y, keep)
    tk, yk = t[keep] + t0_s, y[keep]
    h = SensorHealth(NAMES, FS)
    out, last = [], None
    for a in range(0, len(tk), BLOCK):
        block, lost = fill_channel_gaps(yk[a:a + BLOCK], last)
        last = block[-1]
        h.add(block, tk[a], missing[a:a + BLOCK].sum(axis=0) + lost)
        out.append((tk[min(a + BLOCK, len(tk)) - 1] - t0_s,
                    {c: f.kind for c, f in h.faults.items()}))
    return out, h


def test_a_healthy_record_names_no_channel(record):
    t, y, _ = record
    named = [(round(s, 1), f) for s, f in health_run(t, y)[0] if f]
    assert named == []


@pytest.mark.parametrize('kind', list(KINDS))
def test_each_fault_is_named_on_its_channel_only(record, kind):
    t, y, _ = record
    out = health_run(t, inject(t, y, kind))[0]
    during = [f for s, f in out if FAULT_S[0] + DETECT_S <= s < FAULT_S[1]]
    named = sum(f.get(CH) == KINDS[kind] for f in during)
    others = sum(any(c != CH for c in f) for s, f in out)
    assert named >= 0.95 * len(during), (kind, named, len(during))
    assert others == 0, (kind, [(s, f) for s, f in out if any(c != CH for c in f)][:3])
    # re-enters: healthy again once healthy for clear_samples (default EVIDENCE_S) after
    # its last faulty block (rare-event counts hold for EVIDENCE_S themselves)
    assert all(not f for s, f in out if s >= FAULT_S[1] + 2 * EVIDENCE_S + 1.0), kind


def test_onsets_are_said_in_seconds_from_the_start_of_the_stream(record):
    """Epoch stamps (as live): a gain step at 60 s reads 'at 60.0 s' (its first block),
    not the epoch time; through the monitor too, whose hop_phase leaves its first
    samples out of the windows but not out of the clock (the stream starts at its first
    sample given)."""
    t, y, _ = record
    y = inject(t, y, 'gain x10')
    n = int(100.0 * FS)
    _, h = health_run(t[:n], y[:n], t0_s=1.7e9)
    texts = h.texts()
    assert len(texts) == 1 and texts[0].startswith(f'sensor ch{CH}: gain step x') \
        and texts[0].endswith(' at 60.0 s'), texts
    mon = ModalMonitor(N_CH, False, MonitorConfig(sample_rate_hz=FS, hop_phase=0.5),
                       channel_names=NAMES)
    seen = set()
    for a in range(0, int(100.0 * FS), BLOCK):
        for r in mon.add(y[a:a + BLOCK], 1.7e9 + t[a]):
            seen.update(r.sensor_faults)
    # its health blocks start after the left-out samples: the onset is the first one
    # holding the step, within a block (0.5 s) of 60 s
    assert mon.health.origin_s == 1.7e9 and len(seen) == 1, seen
    text = seen.pop()
    assert text.startswith(f'sensor ch{CH}: gain step x') and text.endswith(' s'), text
    assert abs(float(text.split(' at ')[1][:-2]) - 60.0) <= 0.5, text


def test_a_level_change_of_every_channel_is_not_a_sensor_fault(record):
    """The excitation x5 on every channel at once: the levels relative to the others do
    not move, so no gain step is named."""
    t, y, _ = record
    y = y.copy()
    y[t >= FAULT_S[0]] *= 5.0
    assert not any(f for _, f in health_run(t, y)[0])


def quantise(x, step):
    """``x`` rounded to multiples of ``step``: an encoder's or a coarse ADC's codes."""
    return step * np.round(x / step)


def level_cycled(t, y):
    """``y`` with every channel's level cycled x10 (a raised cosine in log level over
    the record): loud and quiet stretches, as under traffic or a machine's duty."""
    return y * 10.0 ** (0.5 * (1.0 - np.cos(2.0 * np.pi * t / DURATION_S)))[:, None]


@pytest.mark.parametrize('step_sd', [0.02, 0.25, 0.5, 1.0])
@pytest.mark.parametrize('cycled', [False, True])
def test_a_coarsely_quantised_healthy_channel_is_not_clipping(record, step_sd, cycled):
    """An encoder's codes repeat every value, the extreme ones too, but the count falls
    towards the extreme level; down to 1 std per code (5-7 codes in use; cycled: of the
    quietest 10 s, whose level a code of the whole record's std would leave constant)
    nothing is named."""
    t, y, _ = record
    y = level_cycled(t, y) if cycled else y.copy()
    y[:, CH] = quantise(y[:, CH], step_sd * y[t < 10.0, CH].std())
    named = [(round(s, 1), f) for s, f in health_run(t, y)[0] if f]
    assert named == [], (step_sd, cycled, named[:3])


def test_a_slow_quantised_sine_and_repeated_samples_are_not_clipping(record):
    """The flat top of a smooth peak: a 0.7 Hz sine at 100 Hz, quantised to 1/8 of its
    amplitude (the top code holds up to 2.4 times the next one's samples), on one
    channel (named as hum, a line of its own, but not clipping); and every sample held
    twice (a logger writing a slower sensor's values at its own rate) on another."""
    t, y, _ = record
    y = y.copy()
    amp = 3.0 * y[:, CH].std()
    y[:, CH] = quantise(y[:, CH] + amp * np.sin(2 * np.pi * 0.7 * t), amp / 8.0)
    y[1::2, 0] = y[0::2, 0][:len(y[1::2])]
    kinds = {k for _, f in health_run(t, y)[0] for k in f.values()}
    assert 'clipping' not in kinds, kinds


@pytest.mark.parametrize('step_sd', [0.0, 0.02])
def test_clipping_at_half_range_is_named_from_its_first_flat_top(record, step_sd):
    """Clipping at 50 % of the fault span's peak on a level-cycled record (the quiet
    start of the span never reaches the range), unquantised and at 1/50 std per code:
    named from its first flat top on, until the end of the span, and never before it
    or on another channel."""
    t, y, _ = record
    y = level_cycled(t, y)
    if step_sd:
        y[:, CH] = quantise(y[:, CH], step_sd * y[:, CH].std())
    clipped = inject(t, y, 'clipping')
    first_s = t[np.argmax(clipped[:, CH] != y[:, CH])]
    out = health_run(t, clipped)[0]
    during = [f for s, f in out if first_s + DETECT_S <= s < FAULT_S[1]]
    assert FAULT_S[0] < first_s < FAULT_S[1] - 20.0 and during, first_s
    named = sum(f.get(CH) == 'clipping' for f in during)
    assert named >= 0.95 * len(during), (named, len(during))
    assert not any(f for s, f in out if s < first_s), first_s
    assert not any(c != CH for s, f in out for c in f)


def monitor_run(t, y):
    mon = ModalMonitor(N_CH, False, MonitorConfig(sample_rate_hz=FS), channel_names=NAMES)
    keep, _ = condition_record(t, y, NAMES)
    tk = t[keep]
    blocks = np.arange(len(tk)) // BLOCK
    return mon, feed_record(mon, tk, y[keep], blocks, dropped_before(y, keep))


@pytest.fixture(scope='module')
def healthy_run(record):
    t, y, _ = record
    mon, res = monitor_run(t, y)
    assert [r.t_end_s for r in res if r.level != OK or r.sensor_faults] == []
    return mon, res


# 'nan': a NaN is a gap of its channel only (stream.fill_channel_gaps), the other five
# keep every sample, so the modes are tracked as with any other fault
@pytest.mark.parametrize('kind', ['gain x10', 'constant', 'hum', 'nan'])
def test_modes_are_tracked_on_the_other_channels_and_no_stiffness_change_claimed(
        record, healthy_run, kind):
    t, y, _ = record
    mon, res = monitor_run(t, inject(t, y, kind))
    base = [tr.baseline_hz for tr in res[-1].report.modes if not tr.is_new]
    ref = [tr.baseline_hz for tr in healthy_run[1][-1].report.modes if not tr.is_new]
    assert len(base) == len(ref) >= 4
    W = mon.cfg.window_s
    during = [r for r in res if FAULT_S[0] + DETECT_S <= r.t_end_s - W
              and r.t_end_s <= FAULT_S[1]]
    named = sum(any(s.startswith(f'sensor ch{CH}: {KINDS[kind]}') for s in r.sensor_faults)
                for r in during)
    assert named >= 0.95 * len(during), (kind, named, len(during))
    assert not any(s.split(':')[0] != f'sensor ch{CH}' for r in res for s in r.sensor_faults)
    claims = [(r.t_end_s, r.level, r.severity) for r in res if r.level != OK]
    assert claims == [], (kind, claims[:5])
    # tracked on the remaining channels: the healthy run's modes seen, their shifts no
    # larger than that run's in the same windows plus 1 % (the lowest mode, near the
    # band's edge, scatters by several % in both)
    def shifts(run):
        return {round(r.t_end_s, 2): [abs(tr.shift_percent) for tr in r.report.modes
                                      if not tr.is_new and np.isfinite(tr.freq_hz)]
                for r in run if FAULT_S[0] + DETECT_S <= r.t_end_s - W <= FAULT_S[1] - W}
    ok = shifts(healthy_run[1])
    ok_max = max(max(v) for v in ok.values())
    got = shifts(res)
    # five channels see the modes less often than six: at least 3 in every window and on
    # average at most one fewer than the healthy run
    assert min(len(v) for v in got.values()) >= 3, (kind, got)
    assert np.mean([len(v) for v in got.values()]) >= \
        np.mean([len(v) for v in ok.values()]) - 1.0, (kind, got)
    for t_end, seen in got.items():
        assert max(seen) < ok_max + 1.0, (kind, t_end, max(seen), ok_max)


def test_a_real_stiffness_loss_during_a_sensor_fault_is_damage(record):
    """A gain x10 on ch3 from 60 s and, from 90 s on, every spring 20 % weaker (modes
    10.6 % lower): the fault named, the stiffness change raised to ERROR."""
    t, y, (M, K, C) = record
    y = inject(t, y, 'gain x10')
    Mc, Kc, Cc, _ = chain(N_CH, 0.8 * K_N_M)
    _, yc = simulate_chain(Mc, Kc, Cc, FS, DURATION_S - 90.0, seed=8)
    late = t >= 90.0
    y[late] = yc[:np.count_nonzero(late)]
    y[late & (t < FAULT_S[1]), CH] *= 10.0
    mon, res = monitor_run(t, y)
    cracked = [r for r in res if 90.0 + mon.cfg.window_s <= r.t_end_s <= FAULT_S[1]]
    assert cracked and all(any(s.startswith(f'sensor ch{CH}: gain step') for s in r.sensor_faults)
                           for r in cracked)
    levels = [r.level for r in cracked]
    assert levels.count(2) >= 0.9 * len(levels), [(r.t_end_s, r.level) for r in cracked]


def test_too_few_healthy_channels_blind_with_the_reason(record):
    t, y, _ = record
    y = y.copy()
    sel = (t >= FAULT_S[0]) & (t < FAULT_S[1])
    y[sel, :4] = 0.5                      # four of six constant
    mon, res = monitor_run(t, y)
    during = [r for r in res if FAULT_S[0] + 1.0 <= r.t_end_s <= FAULT_S[1]]
    assert during and all(r.blind and r.blind.startswith('too few healthy channels: 2 of 6')
                          and r.level != OK for r in during), during[0].blind


def test_hum_on_a_gearbox_channel_is_named_from_the_monitors_own_spectra():
    """With a measured input (FRF: Hann segments) the line search reads the monitor's
    accumulator, not FFTs of its own: a 50 Hz line of the channel's std on one planet
    sensor from 20 to 40 s is named hum on that channel within 5 s and in every block
    after; no channel is named in the healthy stream, no other in the hum's, and no
    window leaves OK."""
    from gearbox_sim.simulator import GearboxSimulator
    fs, block = 5000.0, 1250
    data = GearboxSimulator(sample_rate_hz=fs, seed=1).step(int(40 * fs))
    t, y = data[:, 0], data[:, 1:]
    for hum in (False, True):
        yy = y.copy()
        if hum:
            on = t >= 20.0
            yy[on, 3] += np.sqrt(2.0) * y[:, 3].std() * np.sin(2 * np.pi * 50.0 * t[on])
        mon = ModalMonitor(y.shape[1] - 1, True, MonitorConfig(sample_rate_hz=fs))
        assert not mon.health._own          # no second FFT of the samples
        named, res = [], []
        for a in range(0, len(t), block):
            res += mon.add(yy[a:a + block], t[a])
            named.append((t[a + block - 1], {c: f.kind for c, f in mon.health.faults.items()}))
        assert res and all(r.level == OK for r in res), [(r.t_end_s, r.level) for r in res]
        if not hum:
            assert not any(f for _, f in named), [x for x in named if x[1]][:3]
            continue
        assert all(f == {3: 'hum'} for s, f in named if s >= 25.0), \
            [x for x in named if x[0] >= 25.0 and x[1] != {3: 'hum'}][:3]
        assert not any(f for s, f in named if s < 20.0)


def test_line_search_reads_the_monitors_auto_spectra_and_medians_as_numpy():
    # the hum search's light reads are the accumulator's full spectra (to rounding); the spike
    # test's row medians equal numpy's for odd and even lengths
    acc = CrossSpectrumAccumulator(4, 1000.0, 256, max_segments=20)
    acc.add(np.random.default_rng(5).standard_normal((4000, 4)) * [1.0, 1e-3, 1e3, 2.0])
    full = acc.spectra(3, 12)
    assert np.allclose(acc.auto_spectra(3, 12, range(4)), full.auto(range(4)), rtol=1e-12,
                       atol=0.0)
    f = acc.freqs_hz
    band = acc.spectra(3, 12, (f[40], f[42]))
    assert np.array_equal(band.entries([2], range(4))[:, 0, :],
                          full.entries([2], range(4), slice(40, 43))[:, 0, :])
    a = np.random.default_rng(6).standard_normal((5, 1001))
    for x in (a, a[:, :1000]):
        assert np.array_equal(_row_median(x), np.median(x, axis=1, keepdims=True))


# streams at a multiple of real time: on the real-time worker (test/conftest.py)
@pytest.mark.xdist_group('real_time')
def test_live_node_names_a_dead_channel_and_clears_when_it_is_back(node_process, ros_node,
                                                                   record):
    """The real node over DDS, output-only, 0.5 s blocks at 4x real time: 30 s healthy,
    ch3 dead (zeros) for 15 s, healthy again: the sensor task OK, WARN 'sensor ch3:
    constant', OK (the status's level is the worst task's: the modal tracking's own
    words may add to it)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    t, y, _ = record
    diag = node_process('diagnostics', params={
        'input_channel': '', 'window_s': 10.0, 'publish_period_s': 0.25,
        'stale_timeout_s': 30.0}, ros_args=['-r', '__ns:=/sh', '-r', 'gearbox/vibration:=/sh/vib'])
    watcher = StatusWatcher(ros_node, 'sh/diagnostics: modal tracking')
    pub = ros_node.create_publisher(Float64MultiArray, '/sh/vib', QoSProfile(
        depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    assert wait_for(lambda: pub.get_subscription_count() > 0, 30), diag.output()
    y = y.copy()
    dead = (t >= 30.0) & (t < 45.0)
    y[dead, CH] = 0.0
    phases = {}

    def seen(pred, key):
        h = watcher.last()
        if h is not None and pred(h):
            phases.setdefault(key, (h[0], h[1], h[2].get('sensor_health'),
                                    h[2].get('sensor_faulty_channels')))

    try:
        wall0 = time.monotonic()
        for a in range(0, int(75.0 * FS), BLOCK):
            table = np.column_stack([1.7e9 + t[a:a + BLOCK], y[a:a + BLOCK]])
            pub.publish(table_to_msg(table, ['time'] + NAMES))
            s = t[a]
            if 25.0 <= s < 30.0:
                seen(lambda h: h[2].get('sensor_health') == 'OK', 'before')
            elif 36.0 <= s < 45.0:
                seen(lambda h: h[2].get('sensor_health') == 'WARN', 'dead')
            elif s >= 60.0:
                seen(lambda h: h[2].get('sensor_health') == 'OK', 'after')
            delay = wall0 + (a + BLOCK) / FS / 4.0 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        after = watcher.wait(lambda h: h[2].get('sensor_health') == 'OK'
                             and float(h[2].get('window_end_s', 0)) > 1.7e9 + 60.0, 20)
        phases.setdefault('after', after and (after[0], after[1], 'OK', ''))
        last = watcher.wait(lambda h: True, 1)
        assert phases.get('before') and phases.get('dead') and phases.get('after'), \
            (phases, watcher.last())
        level, message, _, aside = phases['dead']
        assert aside == 'ch3', phases        # set aside from the identification
        # named at its time from the stream's start (the stamps: epoch + 30 s)
        assert level == 'WARN' and 'sensor ch3: constant 0 at 30.0 s' in message, phases
        assert 'crack suspected' not in message and 'stiffness change' not in message
        assert 'sensor' not in phases['after'][1] and 'sensor' not in phases['before'][1], phases
        assert last[2]['sensor_faulty_channels'] == '', last[2]      # re-admitted
        assert last[2]['sensor_channels'] == ','.join(NAMES), last[2]
    finally:
        print('--- diagnostics log (shown when the test fails) ---\n' + diag.output()[-3000:])
    assert diag.alive() and diag.stop() == 0
