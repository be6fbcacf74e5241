"""`cm_sim fleet`: namespaced gearbox + diagnostics pairs, each machine on its own stream.

Two real pairs over DDS for a short wall-time run, both in one node_host process and
as a process per node; gearbox 2 runs with the
Table 2 crack factor 0.8 from the start, so its true and estimated modes must
be sqrt(0.8) of gearbox 1's: a diagnostics node listening to the wrong
gearbox (or to both) would show up here.
"""
import json
import math
import os
import re
import subprocess
import sys

import pytest

CM_SIM = os.path.join(os.path.dirname(sys.executable), 'cm_sim')


def _cm_sim(*args, timeout_s=240):
    return subprocess.run([CM_SIM, *args], capture_output=True, text=True, timeout=timeout_s,
                          env=dict(os.environ))


@pytest.mark.parametrize('hosts', ['1', '0'], ids=['one_node_host', 'process_per_node'])
def test_two_pairs_each_see_their_own_gearbox(tmp_path, hosts):
    out = tmp_path / 'fleet.json'
    r = _cm_sim('fleet', '--gearboxes', '2', '--duration', '14', '--output', str(tmp_path),
                '--hosts', hosts,
                '--diag-param', 'window_s=3.0', '--diag-param', 'baseline_windows=2',
                '--gearbox-param', '2:mesh_stiffness_factor=0.8', '--json', str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    machines = json.loads(out.read_text())['machines']
    assert [m['namespace'] for m in machines] == ['gb1', 'gb2']
    assert [m['hardware_id'] for m in machines] == ['gearbox_1', 'gearbox_2']
    names = [m['status_name'] for m in machines]
    assert all(n.endswith(': modal tracking') for n in names), names
    assert len(set(names)) == 2, f'status names are not distinct: {names}'
    for m in machines:
        assert m['namespace'] in m['status_name'], m['status_name']
        v = m['values']
        assert v['input_rate_hz'] == pytest.approx(5000.0, rel=1e-3)
        # 0.25 s blocks over a 14 s wall run whose start-up takes seconds: 53-57 on a quiet
        # machine, 50 under load; more than 10 s of stream says the stream flowed
        assert v['blocks_received'] > 40
        assert m['level'] in ('OK', 'WARN', 'ERROR'), (m['level'], m['message'])
        # printed table: one line per machine with its hardware_id, status name and message
        assert any(m['hardware_id'] in line and m['status_name'][:34] in line
                   and m['message'] in line for line in r.stdout.splitlines()), r.stdout
    healthy, cracked = (m['true_hz'] for m in machines)
    assert healthy and cracked
    # ground truth per namespace: factor 0.8 scales every mode by sqrt(0.8)
    for k in healthy:
        assert cracked[k] / healthy[k] == pytest.approx(math.sqrt(0.8), rel=1e-3)
    # each diagnostics tracks its own gearbox's modes (within 1 %), not the other's
    for m in machines:
        est, truth = m['est_hz'], list(m['true_hz'].values())
        assert est, f"{m['namespace']}: no modal estimate ({m['message']})"
        for f in est.values():
            nearest = min(truth, key=lambda t: abs(t - f))
            assert abs(f - nearest) / nearest < 0.01, (m['namespace'], est, truth)
    # the baselines say which gearbox each learnt: every baseline mode is one of its own
    # gearbox's (1 %), and each baseline holds a mode 5 % from all of the other's (gearbox 1's
    # 151.3 Hz and gearbox 2's 149.8 Hz modes are 1 % apart, so the 5 % test is what tells
    # them apart; a 3 s window may miss a mode in the baseline). A 3 s window's σ at 150 Hz is
    # about 0.52 Hz (mode_i_freq_std_hz), 0.37 Hz for the mean of 2: 1 % is 4 σ of it (a
    # baseline of 150.55 Hz for 149.77, 0.52 %, was seen in a fresh clone's run)
    bases = [[v for k, v in m['values'].items()
              if re.fullmatch(r'mode_\d+_baseline_hz', k)] for m in machines]
    truths = [list(healthy.values()), list(cracked.values())]
    for base, own, other in zip(bases, truths, truths[::-1]):
        assert base and all(min(abs(f - t) / t for t in own) < 0.01 for f in base), (base, own)
        assert any(min(abs(f - t) / t for t in other) > 0.05 for f in base), (base, other)


@pytest.mark.parametrize('args, words', [
    (['--gearboxes', '0'], '--gearboxes must be at least 1'),
    (['--gearboxes', '2', '--gearbox-param', '3:mesh_stiffness_factor=0.8'], 'no gearbox 3'),
    (['--gearboxes', '1', '--diag-param', 'window_s'], 'expected KEY=VALUE'),
    (['--gearboxes', '1', '--hosts', '-1'], '--hosts must be 0'),
])
def test_bad_arguments_one_line(args, words, tmp_path):
    r = _cm_sim('fleet', '--output', str(tmp_path), *args, timeout_s=60)
    assert r.returncode != 0
    assert words in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_fleet_gearboxes_send_quarter_second_blocks_unless_told():
    """A fleet's gearboxes send 0.25 s blocks (4 messages/s each, at any sample rate); a
    --gearbox-param block_size, for all or for one gearbox, still wins."""
    from condition_monitoring_sim.runner import fleet_scenario
    sc = fleet_scenario(3, 10.0, 5000.0, extra_gearbox=None, per_gearbox={2: {'block_size': 50}})
    sizes = [n.params['block_size'] for n in sc.nodes if n.executable == 'gearbox_sim']
    assert sizes == [1250, 50, 1250]
    sc = fleet_scenario(2, 10.0, 20000.0, extra_gearbox={'block_size': 1000})
    assert [n.params['block_size'] for n in sc.nodes if n.executable == 'gearbox_sim'] == [1000] * 2
