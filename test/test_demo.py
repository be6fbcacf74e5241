"""`cm_sim demo`: the real gearbox_sim process, a healthy and a cracked phase, a summary
whose numbers are checked against the model (paper eqs 22-23, Table 2)."""
import json
import math
import subprocess

import numpy as np
import pytest

from conftest import executable
from gearbox_sim.model import GearboxParams, modal_analysis


def model_hz(factor):
    m = modal_analysis(GearboxParams(), factor)
    return m.freq_hz[m.flexible]


def test_demo_healthy_then_cracked(tmp_path):
    out = tmp_path / 'summary.json'
    res = subprocess.run([executable('cm_sim'), 'demo', '--duration', '6', '--crack-at', '3',
                          '--output', str(out)], capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stdout + res.stderr
    s = json.loads(out.read_text())

    # every sample of both phases arrived, as one continuous record
    assert s['samples'] == s['samples_expected'] == 6 * 5000
    assert s['gaps'] == 0 and s['bad_messages'] == 0
    assert s['sim_seconds'] == pytest.approx(6.0, abs=1e-9)
    assert s['crack_at_s'] == pytest.approx(3.0, abs=1e-9)
    assert s['channels'] == ['time', 'input_torque', 'sun', 'planet_1', 'planet_2', 'planet_3',
                             'carrier']
    assert s['node_exit_code'] == 0
    assert s['wall_seconds'] < 60

    # ground truth before/after: the model's frequencies; the paper's rad/s values
    h, c = s['healthy'], s['cracked']
    assert np.allclose(h['freq_hz'], model_hz(1.0), rtol=1e-9)
    assert np.allclose(c['freq_hz'], model_hz(0.8), rtol=1e-9)
    assert np.allclose(h['omega0_rad_s'], [950.6, 950.6, 1052.1, 1570.1], atol=0.1)  # eq 23
    assert np.allclose(c['omega0_rad_s'][:3], [850.2, 850.2, 941.0], atol=0.1)        # Table 2
    assert h['mesh_factors'] == [1.0] * 6
    assert np.allclose(c['mesh_factors'], 0.8, rtol=1e-12)

    # measured: the sun channel's spectral peak sits on a rotational mode (the planet
    # pair is invisible on the sun, DESIGN §5) and drops by sqrt(0.8) with the crack
    rotational_h, rotational_c = model_hz(1.0)[2:], model_hz(0.8)[2:]
    assert np.min(np.abs(rotational_h - h['sun_peak_hz'])) < 2.0, h['sun_peak_hz']
    assert np.min(np.abs(rotational_c - c['sun_peak_hz'])) < 2.0, c['sun_peak_hz']
    assert c['sun_peak_hz'] / h['sun_peak_hz'] == pytest.approx(math.sqrt(0.8), rel=0.015)

    # the printed summary carries the same numbers
    assert 'healthy' in res.stdout and 'cracked' in res.stdout
    assert f"{h['freq_hz'][3]:.2f}" in res.stdout and f"{c['freq_hz'][3]:.2f}" in res.stdout
    assert f"{s['samples']} of {s['samples_expected']}" in res.stdout
    assert 'sim ' in res.stdout  # progress lines


def test_demo_bad_arguments_one_line_error():
    res = subprocess.run([executable('cm_sim'), 'demo', '--duration', '4', '--crack-at', '9'],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.strip().count('\n') == 0 and 'crack-at' in res.stderr, res.stderr
