"""`cm_sim demo`: the whole graph as real processes on sim time; its summary is checked
against the model (paper eqs 22-23, Table 2), its recording with `rosbags`."""
import json
import os
import subprocess

import numpy as np
import pytest

from conftest import executable
from gearbox_sim.model import GearboxParams, modal_analysis


def model_hz(factor):
    m = modal_analysis(GearboxParams(), factor)
    return m.freq_hz[m.flexible]


@pytest.fixture(scope='module')
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp('demo')
    summary = out / 'summary.json'
    # at half the scenario's 4x real time: the graph must keep up with the sim as it runs, and
    # beside other tests (the suite in parallel) 4x starved diagnostics of samples; whether a
    # machine keeps up at 4x is a timing target for benchmarks, what is checked here is not
    res = subprocess.run([executable('cm_sim'), 'demo', '--duration', '36', '--crack-at', '20',
                          '--real-time-factor', '2', '--output', str(out), '--json', str(summary)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    return res, json.loads(summary.read_text())


def test_demo_truth_estimates_and_detection(demo_run):
    res, s = demo_run
    assert s['sim_time_s'] == pytest.approx(36.0, abs=0.2)
    assert [ok for *_, ok, _ in s['events']] == [True]
    (m,) = s['machines']
    true_before = np.array(list(m['true_before_hz'].values()))
    true_after = np.array(list(m['true_after_hz'].values()))
    np.testing.assert_allclose(np.sort(true_before), np.sort(model_hz(1.0)), rtol=1e-9)
    np.testing.assert_allclose(np.sort(true_after), np.sort(model_hz(0.8)), rtol=1e-9)
    # the rotational modes (the ones the sun torque excites) are identified within 0.5 %
    for truth, est in ((model_hz(1.0)[2:], m['est_before_hz']), (model_hz(0.8)[2:], m['est_after_hz'])):
        est = np.array(list(est.values()))
        for f in truth:
            assert np.min(np.abs(est - f)) / f < 0.005, (f, est)
    # issue 3's target: the Table 2 crack flagged ERROR within 5 s of onset
    assert m['error_delay_s'] is not None and 0 < m['error_delay_s'] <= 5.0, m
    assert m['false_alarms_before_crack'] == 0
    assert m['level_end'] == 'ERROR'
    # the printed table carries the same numbers and the progress went to stderr
    assert f"{model_hz(0.8)[3]:.2f}" in res.stdout
    assert 'sim ' in res.stderr


def test_demo_compactor_recording_and_report(demo_run):
    _, s = demo_run
    (c,) = s['compactors']
    assert 0.8 < c['degree_of_compaction'] <= 1.0
    assert c['energy_kj'] > 0
    assert os.path.getsize(s['report']) > 20_000
    from rosbags.highlevel import AnyReader
    from pathlib import Path
    with AnyReader([Path(s['bag'])]) as reader:
        topics = {c.topic: c.msgcount for c in reader.connections}
    for t in ('/gearbox/vibration', '/gearbox/true_modes', '/diagnostics', '/compactor/state',
              '/compactor/density', '/clock'):
        assert topics.get(t, 0) > 0, (t, topics)
    # 36 s at 5 kHz in blocks of 100: every block recorded
    assert topics['/gearbox/vibration'] >= 0.98 * 36 * 5000 / 100


def test_demo_bad_arguments_one_line_error():
    res = subprocess.run([executable('cm_sim'), 'demo', '--duration', '4', '--crack-at', '9'],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().count('\n') == 0 and 'crack-at' in res.stderr, res.stderr
