"""Soak: one simulated hour of a healthy, noisy gearbox on sim time.

gearbox_sim (5 kHz, blocks of 1 s, 5 % sensor noise, /clock source) paced at
SOAK_RTF times real time, diagnostics with use_sim_time. Over the hour:
resident memory of both processes stays flat after warm-up, the identified
frequencies do not drift (first windows vs last windows, both against
gearbox/true_modes), and the level never leaves OK (no WARN/ERROR status and
no level change in the node's log). Every block is analysed: no time gaps,
no bad input, ~3600 hops judged (a long-window fit, or while steady the short window
alone: steady_hops).

Pacing: the simulator alone runs an hour in ~10 s, but at real_time_factor 0
it would outrun the analysis (~25 ms of compute per simulated second since the
band reaches 0.4 fs, with the short window's analyses on top) and the blocks
(280 kB each) would pile up in the node's queue. SOAK_RTF keeps the analysis
ahead with room for a loaded machine: at 30 the queue no longer drained here,
at 15 it holds with nothing left to drain.
"""
import os
import time

import numpy as np
import pytest
from conftest import wait_for
from hardening_support import StatusWatcher, is_baseline_ok, mode_values, rss_mb

SIM_HOUR_S = float(os.environ.get('CM_SIM_SOAK_S', 3600.0))
SOAK_RTF = float(os.environ.get('CM_SIM_SOAK_RTF', 15.0))
WARMUP_S = 600.0         # sim seconds before the memory reference is taken
WALL_LIMIT_S = 900.0       # against a hang only: 240 s at SOAK_RTF, slower beside other tests

pytestmark = pytest.mark.soak


def test_one_simulated_hour(node_process, ros_node):
    from cm_base.messages import msg_to_scalars, time_to_seconds
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import Float64MultiArray

    clock, truth = {}, []
    ros_node.create_subscription(Clock, '/clock',
                                 lambda m: clock.__setitem__('t', time_to_seconds(m.clock)), 10)
    latched = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ros_node.create_subscription(Float64MultiArray, '/soak/gearbox/true_modes',
                                 lambda m: truth.append(msg_to_scalars(m)), latched)
    watcher = StatusWatcher(ros_node, name='soak/diagnostics: modal tracking')
    wall0 = time.monotonic()
    gear = node_process('gearbox_sim', params={
        'real_time_factor': SOAK_RTF, 'block_size': 5000, 'sample_rate_hz': 5000.0,
        'noise_rel': 0.05, 'publish_clock': True, 'seed': 21}, ros_args=['-r', '__ns:=/soak'])
    diag = node_process('diagnostics', params={
        'use_sim_time': True, 'publish_period_s': 0.25, 'stale_timeout_s': 10.0,
        'hardware_id': 'soak'}, ros_args=['-r', '__ns:=/soak'])
    assert wait_for(lambda: 't' in clock, 60), gear.output()
    t0 = clock['t']

    def sim_s():
        return clock['t'] - t0

    rss = []   # (sim s, gearbox MB, diagnostics MB)
    while sim_s() < SIM_HOUR_S:
        assert gear.alive() and diag.alive(), (gear.output()[-2000:], diag.output()[-2000:])
        assert time.monotonic() - wall0 < WALL_LIMIT_S, (
            f'only {sim_s():.0f} sim s in {WALL_LIMIT_S} s wall', watcher.last())
        rss.append((sim_s(), rss_mb(gear.proc.pid), rss_mb(diag.proc.pid)))
        time.sleep(2.0)
    wall_sim = time.monotonic() - wall0
    # the analysis finishes its queue, then the final status; every hop is judged: a
    # long-window fit, or while steady the short window alone (steady_hops)
    def hops_judged():
        kv = (watcher.last() or [0, 0, {}])[2]
        return int(float(kv.get('windows_analysed', 0))) + int(float(kv.get('hops_steady', 0)))
    assert wait_for(lambda: (watcher.last() or [0, 0, {}])[2].get('analysis_backlog_blocks') == '0'
                    and hops_judged() >= 0.95 * SIM_HOUR_S, 120), \
        (watcher.last(), diag.output()[-2000:])
    rss.append((sim_s(), rss_mb(gear.proc.pid), rss_mb(diag.proc.pid)))
    wall_total = time.monotonic() - wall0
    last = watcher.last()
    gear_code, diag_code = gear.stop(), diag.stop()
    log = diag.output()

    # memory: flat after warm-up
    warm = next(r for r in rss if r[0] >= min(WARMUP_S, SIM_HOUR_S / 6))
    end = rss[-1]
    print(f'\nsoak: {SIM_HOUR_S:.0f} sim s in {wall_sim:.1f} s wall '
          f'(+{wall_total - wall_sim:.1f} s '
          f'to drain) at real_time_factor {SOAK_RTF:g}; RSS gearbox_sim {rss[0][1]:.0f} -> '
          f'{warm[1]:.0f} (sim {warm[0]:.0f} s) -> {end[1]:.0f} MB, diagnostics {rss[0][2]:.0f} '
          f'-> {warm[2]:.0f} -> {end[2]:.0f} MB; windows {last[2]["windows_analysed"]} '
          f'(+{last[2].get("hops_steady", 0)} steady hops), '
          f'blocks {last[2]["blocks_received"]}, gaps {last[2]["time_gaps"]}')
    marks = [next(r for r in rss if r[0] >= k * SIM_HOUR_S / 6) for k in range(1, 6)]
    print('  RSS (sim s: gearbox_sim, diagnostics MB): ' + ', '.join(
        f'{r[0]:.0f}: {r[1]:.0f}, {r[2]:.0f}' for r in marks + [end]))
    # RSS swings by tens of MB with the blocks in flight (280 kB each, spikes of +50 MB
    # seen): compare medians of the first and second halves after warm-up, which a steady
    # leak would separate
    early = np.median([r[2] for r in rss if warm[0] <= r[0] < SIM_HOUR_S / 2])
    late = np.median([r[2] for r in rss if r[0] >= SIM_HOUR_S / 2])
    print(f'  diagnostics RSS median {early:.0f} MB (warm-up to half) -> {late:.0f} MB (2nd half)')
    assert end[1] - warm[1] < 20.0, rss
    assert late - early < 30.0, (early, late, rss)

    # every block analysed, nothing bad, clean exits
    kv = last[2]
    assert int(kv['time_gaps']) == 0 and int(kv['bad_input_total']) == 0, kv
    assert int(kv['blocks_received']) >= 0.98 * SIM_HOUR_S, kv   # all but start-up's
    assert gear_code == 0 and diag_code == 0, (gear_code, diag_code)

    # no false alarm: never WARN/ERROR, and no level change logged by the node
    levels = {h[0] for h in watcher.history}
    assert levels <= {'OK', 'STALE'}, sorted({h[:2] for h in watcher.history
                                              if h[0] not in ('OK', 'STALE')})[:5]
    assert ' -> WARN' not in log and ' -> ERROR' not in log, log[-3000:]
    assert 'baseline relearned' not in log, log[-3000:]

    # no drift: first vs last identified frequencies, both against the truth
    true_hz = np.array(sorted(v for k, v in truth[-1].items() if k.startswith('mode_')))
    ok = [h for h in watcher.history if is_baseline_ok(h)]
    assert ok, watcher.history[-5:]
    first, final = mode_values(ok[0][2]), mode_values(last[2])
    base_first = mode_values(ok[0][2], 'baseline_hz')
    base_last = mode_values(last[2], 'baseline_hz')
    assert len(first) >= 2 and set(first) <= set(final), (first, final)
    # baseline never re-learnt: every value it had at the start, unchanged at the end
    assert all(base_last.get(i) == f for i, f in base_first.items()), (base_first, base_last)
    # a mode that shows up later is one the monitor calls new or one it saw too rarely to
    # enter the baseline while learning (it then keeps that baseline); it raised nothing,
    # the level stayed OK. The wide derived band shows such a weak pole near 36-38 Hz.
    extra = {i: f for i, f in final.items() if i not in first}
    print(f'  modes seen only later: {extra}')
    assert all(last[2].get(f'mode_{i}_new') == 'true' or i in base_last for i in extra), \
        (extra, last[2])
    # the model's modes (the two the sun torque excites): no drift, close to the truth; a
    # weak pole far from every model mode (above) is printed, not judged here
    model = [i for i in first if np.min(np.abs(true_hz - first[i])) / first[i] < 0.05]
    assert len(model) >= 2, (first, true_hz)
    for i in model:
        err_first = np.min(np.abs(true_hz - first[i])) / first[i]
        err_last = np.min(np.abs(true_hz - final[i])) / final[i]
        drift = abs(final[i] - first[i]) / first[i]
        print(f'  mode {i}: first {first[i]:.3f} Hz, last {final[i]:.3f} Hz, '
              f'drift {100 * drift:.4f} %, error vs truth {100 * err_first:.4f} / '
              f'{100 * err_last:.4f} %')
        assert err_first < 2e-3 and err_last < 2e-3, (i, first, final, true_hz)
        assert drift < 2e-3, (i, first, final)
