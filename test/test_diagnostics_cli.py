"""``cm_sim analyze`` on a CSV sample table (the layout 'cm_sim bag export' writes),
run as the real command line."""
import json
import subprocess

import numpy as np
import pytest
from conftest import executable

from gearbox_sim.simulator import GearboxSimulator


@pytest.fixture(scope='module')
def crack_csv(tmp_path_factory):
    """20 s healthy, then mesh stiffness x0.8 (paper Table 2) for 10 s, 5 % sensor noise."""
    sim = GearboxSimulator(sample_rate_hz=5000.0, seed=1, noise_rel=0.05)
    a = sim.step(5000 * 20)
    sim.set_stiffness_factor(0.8)
    b = sim.step(5000 * 10)
    path = tmp_path_factory.mktemp('analyze') / 'vibration.csv'
    np.savetxt(path, np.vstack([a, b]), delimiter=',', header=','.join(sim.channel_names),
               comments='', fmt='%.9g')
    return path, sim.true_modes()[0]


def _run(*args):
    return subprocess.run([executable('cm_sim'), 'analyze', *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_analyze_flags_the_crack(crack_csv):
    path, f_cracked = crack_csv
    res = _run(path, '--baseline-windows', 3, '--json')
    assert res.returncode == 0, res.stderr
    rows = [json.loads(line) for line in res.stdout.splitlines()]
    healthy = [r for r in rows if r['t_end_s'] < 20.0 and r['baseline_ready']]
    assert healthy and all(r['level'] == 'OK' for r in healthy)
    last = rows[-1]
    assert last['level'] == 'ERROR'
    assert abs(last['stiffness_ratio_estimate'] - 0.8) < 0.005
    for m in last['modes']:
        assert abs(m['shift_percent'] - 100 * (np.sqrt(0.8) - 1)) < 0.2
        # what a user needs to judge it: uncertainties, shape, the sequential test's state
        assert 0 < m['freq_std_hz'] < 0.01 * m['freq_hz'] and 0 < m['damping_std'] < 0.01
        assert m['mac_baseline'] > 0.8 and m['message']
        assert np.min(np.abs(f_cracked - m['freq_hz'])) / m['freq_hz'] < 1e-3
    first_error = next(r['t_end_s'] for r in rows if r['level'] == 'ERROR')
    assert first_error - 20.0 <= 5.0
    table = _run(path, '--baseline-windows', 3, '--every', 5)
    assert table.returncode == 0 and 'method frf' in table.stdout
    assert table.stdout.strip().splitlines()[-1].split()[1] == 'ERROR'


def test_analyze_summary_reports_configuration_modes_and_alarms(crack_csv):
    path, f_cracked = crack_csv
    res = _run(path, '--summary')
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert 'configuration: fs 5000 Hz' in out and 'band* ' in out and 'method frf' in out
    rows = [line.split() for line in out.splitlines() if line.strip()[:1].isdigit()]
    freqs = [float(r[1]) for r in rows]
    # the healthy and the cracked modes, each seen in several windows, with damping > 0
    for f in (167.4, 249.9, f_cracked[2], f_cracked[3]):
        assert min(abs(x - f) for x in freqs) / f < 5e-3, (f, freqs)
    assert all(float(r[3]) > 0 for r in rows)
    alarms = next(line for line in out.splitlines() if line.startswith('alarms:'))
    assert int(alarms.split()[1]) >= 1 and 'final level ERROR' in alarms


def test_analyze_bad_input_is_one_line_exit_2(crack_csv, tmp_path):
    path, _ = crack_csv
    res = _run(tmp_path / 'missing.csv')
    assert res.returncode == 2 and res.stderr.count('\n') == 1 and 'cannot read' in res.stderr
    res = _run(path, '--input-channel', 'motor_torque')
    assert res.returncode == 2 and 'missing column(s) motor_torque' in res.stderr
    short = tmp_path / 'short.csv'
    short.write_text('time,input_torque,sun\n' + ''.join(
        f'{k / 5000},{np.sin(k)},{np.cos(k)}\n' for k in range(5000)))
    res = _run(short)
    assert res.returncode == 2 and 'shorter than one' in res.stderr
    junk = tmp_path / 'junk.csv'
    junk.write_text('time,input_torque,sun\n0,1,x\n')
    res = _run(junk)
    assert res.returncode == 2 and 'not a numeric table' in res.stderr


def test_analyze_two_input_channels(tmp_path):
    """Two measured inputs named in --input-channel: multi-input FRFs of a scipy chain
    (forces at masses 0 and 2), every mode in the summary."""
    from test_diagnostics_frf import _two_input_chain
    fs = 1000.0
    (_, _, _, f_true), u, y = _two_input_chain(fs, 90.0, seed=8)
    t = np.arange(len(u)) / fs
    path = tmp_path / 'chain.csv'
    np.savetxt(path, np.column_stack([t, u, y]), delimiter=',', header='time,f0,f2,x0,x1,x2',
               comments='', fmt='%.10g')
    res = _run(path, '--input-channel', 'f0,f2', '--window-s', 30, '--summary')
    assert res.returncode == 0, res.stderr
    assert 'method frf' in res.stdout
    rows = [line.split() for line in res.stdout.splitlines() if line.strip()[:1].isdigit()]
    freqs = [float(r[1]) for r in rows]
    for f in f_true:
        assert min(abs(x - f) for x in freqs) / f < 0.01, (f, freqs)
    res = _run(path, '--input-channel', 'f0,nope')
    assert res.returncode == 2 and 'nope' in res.stderr and len(res.stderr.strip().splitlines()) == 1


def test_analyze_says_it_skipped_overflowing_samples_and_still_flags_the_crack(crack_csv,
                                                                              tmp_path):
    """Finite samples too large for the spectra (1e300) in the cracked part: skipped as a
    gap and said on stderr, the crack still flagged (not an error, not hidden)."""
    path, _ = crack_csv
    data = np.loadtxt(path, delimiter=',', skiprows=1)
    data[5000 * 22:5000 * 22 + 100, 1:] = 1e300
    bad = tmp_path / 'overflow.csv'
    header = open(path).readline().strip()
    np.savetxt(bad, data, delimiter=',', header=header, comments='', fmt='%.9g')
    res = _run(bad, '--baseline-windows', 3, '--json')
    assert res.returncode == 0, res.stderr
    assert 'skipped 1 stretch(es) of samples whose spectra overflow' in res.stderr
    rows = [json.loads(line) for line in res.stdout.splitlines()]
    assert rows[-1]['level'] == 'ERROR' and rows[-1]['t_end_s'] > 29.0
