"""``cm_sim analyze`` on records that miss samples (issue 29 item 3, "gaps are gaps"):
NaN rows and removed rows are gaps, not a refusal and not a rate change, and the monitor
is fed in blocks as the live node is, so the silent-channel check sees what it sees.
A scipy-built 3-mass chain (test/chain_support.py) at 100 Hz, output-only, run as the
real command line."""
import json
import re
import subprocess

import numpy as np
import pytest
from chain_support import chain, simulate_chain
from conftest import executable

FS = 100.0
DURATION_S = 150.0


@pytest.fixture(scope='module')
def record():
    """(times (n,) s, displacements (n, 3), true natural frequencies Hz)."""
    M, K, C, f_true = chain(3, 1e4)
    _, y = simulate_chain(M, K, C, FS, DURATION_S, seed=21)
    return np.arange(len(y)) / FS, y, f_true


def _write(path, t, y):
    np.savetxt(path, np.column_stack([t, y]), delimiter=',', header='time,x0,x1,x2',
               comments='', fmt='%.10g')
    return path


def _run(*args):
    return subprocess.run([executable('cm_sim'), 'analyze', *map(str, args),
                           '--input-channel', ''],
                          capture_output=True, text=True, timeout=300)


def _summary_freqs(path):
    res = _run(path, '--summary')
    assert res.returncode == 0, res.stderr
    rows = [line.split() for line in res.stdout.splitlines() if line.strip()[:1].isdigit()]
    return np.array([float(r[1]) for r in rows]), res


def _nearest(freqs, f):
    return freqs[np.argmin(np.abs(freqs - f))]


def _json(path, *extra):
    res = _run(path, '--json', *extra)
    assert res.returncode == 0, res.stderr
    lines = [json.loads(line) for line in res.stdout.splitlines()]
    missing = lines[0]['missing'] if 'missing' in lines[0] else None
    return missing, [r for r in lines if 't_end_s' in r], res


def test_nan_rows_in_one_channel_are_gaps_named_with_their_share(record, tmp_path):
    t, y, f_true = record
    # a window per hop (no steady hops left out), so that the windows' times tell
    # whether any segment was lost
    clean_windows = _json(_write(tmp_path / 'clean.csv', t, y), '--steady-hops', '1')[1]
    rng = np.random.default_rng(4)
    bad = np.sort(rng.choice(len(t), int(0.005 * len(t)), replace=False))
    y = y.copy()
    y[bad, 1] = np.nan
    path = _write(tmp_path / 'nan.csv', t, y)
    missing, windows, res = _json(path, '--steady-hops', '1')
    runs = 1 + int(np.count_nonzero(np.diff(bad) > 1))   # gaps: runs of adjacent NaN rows
    assert missing['channels']['x1'] == {'samples': len(bad), 'percent': pytest.approx(0.5),
                                         'gaps': runs}
    assert missing['channels']['x0']['samples'] == 0 and missing['rows_dropped'] == 0
    assert missing['sample_rate_hz'] == pytest.approx(FS, rel=1e-9)
    assert f'x1 {len(bad)} (0.50 %' in res.stderr and len(res.stderr.strip().splitlines()) == 1
    # a gap of x1 only: x0 and x2 keep every sample, so no segment is lost and every
    # window of the clean record is analysed, at the same times
    assert [w['t_end_s'] for w in windows] == [w['t_end_s'] for w in clean_windows]
    freqs, _ = _summary_freqs(path)
    for f in f_true:
        assert abs(_nearest(freqs, f) - f) / f < 0.01, (f, freqs)


def test_removed_rows_are_gaps_not_a_lower_rate(record, tmp_path):
    """2 % of the rows removed as 20 lost 0.15 s blocks: the rate stays 100 Hz (the rows
    over the span would read 98 Hz) and the frequencies do not move by 2 %."""
    t, y, f_true = record
    keep = np.ones(len(t), dtype=bool)
    for start in np.linspace(1000, len(t) - 1000, 20).astype(int):
        keep[start:start + 15] = False
    assert abs(np.count_nonzero(~keep) / len(t) - 0.02) < 1e-3
    path = _write(tmp_path / 'removed.csv', t[keep], y[keep])
    missing, windows, res = _json(path)
    assert missing['sample_rate_hz'] == pytest.approx(FS, rel=1e-9)
    assert missing['expected_samples'] == len(t) and missing['rows_dropped'] == 0
    for name in ('x0', 'x1', 'x2'):
        assert missing['channels'][name] == {'samples': 300, 'percent': pytest.approx(2.0),
                                             'gaps': 20}
    assert windows
    freqs, summary = _summary_freqs(path)
    assert 'at 100 Hz' in summary.stdout
    full, _ = _summary_freqs(_write(tmp_path / 'full.csv', t, y))
    for f in f_true:
        got, ref = _nearest(freqs, f), _nearest(full, f)
        assert abs(ref - f) / f < 0.01, (f, full)
        assert abs(got - ref) / ref < 0.005, (f, got, ref)    # a 2 % low rate: -2 %


def test_silent_channel_named_over_a_run_of_zeros_as_fed_in_half_second_blocks(record,
                                                                              tmp_path):
    """40 s of zeros on x2: sensor health names it ('sensor x2: constant 0') in the
    windows over them, window for window as when the monitor is fed 0.5 s blocks, and
    the modes are tracked on x0 and x1 meanwhile (not blind: two of three are left)."""
    from diagnostics.monitor import ModalMonitor, MonitorConfig
    t, y, _ = record
    z0, z1 = 60.0, 100.0
    y = y.copy()
    y[(t >= z0) & (t < z1), 2] = 0.0
    path = _write(tmp_path / 'zeros.csv', t, y)
    _, windows, _ = _json(path)
    y = np.loadtxt(path, delimiter=',', skiprows=1)[:, 1:]    # the digits the CSV holds
    mon = ModalMonitor(3, False, MonitorConfig(sample_rate_hz=FS),
                       channel_names=['x0', 'x1', 'x2'])
    block = int(0.5 * FS)
    live = []
    for a in range(0, len(t), block):
        live += mon.add(y[a:a + block], t[a])
    assert [(r['t_end_s'], r['blind'], r['sensor_faults']) for r in windows] == \
        [(pytest.approx(r.t_end_s, abs=1e-6), r.blind, r.sensor_faults) for r in live]
    W = mon.cfg.window_s
    over = [r for r in windows if r['t_end_s'] - W >= z0 + 0.5 and r['t_end_s'] <= z1]
    assert len(over) >= 15
    assert all(r['sensor_faults'] == ['sensor x2: constant 0 at 60.0 s'] and not r['blind']
               and r['level'] == 'OK' and r['modes'] for r in over), over[0]
    assert not any(r['blind'] or r['sensor_faults'] for r in windows if r['t_end_s'] < z0)


def test_bag_with_nan_samples_and_lost_messages_is_analysed_with_its_gaps(record, tmp_path):
    """A bag of 0.5 s sample blocks, every 25th message lost and a NaN in every 400th
    sample of x0: analysed at 100 Hz, both kinds of missing samples counted as gaps."""
    from cm_base.messages import table_to_msg
    from recording.writer import BagWriter
    t, y, _ = record
    y = y.copy()
    y[::400, 0] = np.nan
    bag = BagWriter(tmp_path / 'gappy.mcap')
    kept = np.zeros(len(t), dtype=bool)
    lost = 0
    for k, a in enumerate(range(0, len(t), 50)):
        if k % 25 == 7:
            lost += 1
            continue
        kept[a:a + 50] = True
        bag.write_message('/gearbox/vibration',
                          table_to_msg(np.column_stack([t[a:a + 50], y[a:a + 50]]),
                                       ['time', 'x0', 'x1', 'x2']),
                          log_time_ns=int(round(t[a] * 1e9)) + 1)
    bag.close()
    missing, windows, res = _json(tmp_path / 'gappy.mcap')
    nan_kept = int(np.count_nonzero(np.isnan(y[kept, 0])))
    assert missing['sample_rate_hz'] == pytest.approx(FS, rel=1e-9)
    # a NaN is a gap of x0 only: its rows stay for x1 and x2
    assert missing['expected_samples'] == len(t) and missing['rows_dropped'] == 0
    assert missing['channels']['x1'] == {'samples': 50 * lost,
                                         'percent': pytest.approx(100 * 50 * lost / len(t)),
                                         'gaps': lost}
    assert missing['channels']['x0']['samples'] == 50 * lost + nan_kept
    assert windows and 'x0 ' in res.stderr


def test_onset_is_said_from_the_start_of_a_record_stamped_in_epoch_seconds(record, tmp_path):
    """The same record with epoch times (as a bag export carries them): a run of zeros on
    x2 from 60 s is named 'at 60.0 s', from the record's start, not at the epoch time."""
    t, y, _ = record
    y = y.copy()
    y[(t >= 60.0) & (t < 100.0), 2] = 0.0
    path = tmp_path / 'epoch.csv'
    np.savetxt(path, np.column_stack([1.7e9 + t, y]), delimiter=',', header='time,x0,x1,x2',
               comments='', fmt=['%.6f'] + ['%.10g'] * 3)      # the stamps to the µs
    _, windows, _ = _json(path)
    named = {s for r in windows for s in r['sensor_faults']}
    assert named == {'sensor x2: constant 0 at 60.0 s'}, named


def test_summary_draws_the_channel_health_strip(record, tmp_path):
    """Issue 29 item 4: `--summary` shows a channel-health strip over the windows, the
    constant channel marked where it was constant (50-100 s of 150 s), the others
    healthy throughout."""
    from diagnostics.synthetic import inject_sensor_fault
    t, y, _ = record
    bad = inject_sensor_fault(t, y, 1, 'constant', (50.0, 100.0))
    res = _run(_write(tmp_path / 'dead.csv', t, bad), '--summary')
    assert res.returncode == 0, res.stderr
    rows = dict(m.groups() for m in re.finditer(r'^ +(\S+) \|([^|]*)\|$', res.stdout, re.M))
    assert set(rows) == {'x0', 'x1', 'x2'}, res.stdout
    assert set(rows['x0'] + rows['x2']) == {'.'}, res.stdout
    x1 = rows['x1']
    # only ever constant: the flat stretch's rounding-noise spectrum, still in the hum
    # search's span after the fault, is no hum (it was named 'hum 47.66 Hz' at 100 s)
    assert 'c' in x1 and set(x1) == {'.', 'c'} and x1[0] == '.' and x1[-1] == '.', res.stdout
    # where: the columns (equal times over the legend's span) marked constant lie in
    # the fault's span, give or take a column, and its reporting after it: until a
    # 10 s window of healthy samples has passed
    a, b = map(float, re.search(r'\(from (\S+) to (\S+) s\)', res.stdout).groups())
    col_s = (b - a) / len(x1)
    first, last = (a + x1.index('c') * col_s, a + (x1.rindex('c') + 1) * col_s)
    assert 50.0 - col_s <= first < 60.0 and 100.0 < last <= 110.0 + col_s, res.stdout
