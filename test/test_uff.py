"""Modal data exchange (issue 33, item 4): ``cm_sim analyze --uff OUT.uff`` writes the
last window's FRFs (UFF dataset 58) and modes (dataset 55), read back here with pyuff and
compared with ``--json``; UFF dataset-58 time histories written with pyuff are an input.
"""
import json

import numpy as np
import pytest

from condition_monitoring_sim.cli import main as cm_sim
from diagnostics.synthetic import simulate

pyuff = pytest.importorskip('pyuff')

RATE_HZ = 1000.0
MODES_HZ = (47.0, 123.0)
RESPONSES = ('acc_1', 'acc_2', 'acc_3')


@pytest.fixture(scope='module')
def record():
    """30 s of a white force and three responses of a two-mode system (2 % noise)."""
    u, y, _ = simulate(MODES_HZ, 30.0, RATE_HZ, gamma_per_s=6.0, n_out=3, noise_rel=0.02,
                       seed=2)
    t = np.arange(len(u)) / RATE_HZ
    return t, u, y


@pytest.fixture(scope='module')
def analysed(record, tmp_path_factory):
    """The record as CSV, analysed with --json --uff."""
    t, u, y = record
    folder = tmp_path_factory.mktemp('uff')
    table = folder / 'record.csv'
    np.savetxt(table, np.column_stack([t, u, y]), delimiter=',', comments='', fmt='%.10g',
               header=','.join(('time', 'force') + RESPONSES))
    out = folder / 'modal.uff'
    return table, out


def _json_lines(text):
    return [json.loads(line) for line in text.splitlines() if line.startswith('{"t_end_s"')]


def test_uff_round_trip_frfs_and_modes_match_the_json(analysed, capsys):
    table, out = analysed
    assert cm_sim(['analyze', str(table), '--input-channel', 'force', '--json',
                   '--uff', str(out)]) == 0
    captured = capsys.readouterr()
    last = _json_lines(captured.out)[-1]
    assert 'UFF datasets' in captured.err
    uff = pyuff.UFF(str(out))
    types = [int(t) for t in uff.get_set_types()]
    sets = [uff.read_sets(k) for k in range(len(types))]
    frfs = [s for s, t in zip(sets, types) if t == 58]
    modes = [s for s, t in zip(sets, types) if t == 55]
    # one H1 FRF per response, of the input, complex, on a frequency axis over the band
    assert len(frfs) == len(RESPONSES)
    for k, s in enumerate(frfs):
        assert int(s['func_type']) == 4 and RESPONSES[k] in s['id1'] and 'force' in s['id1']
        assert int(s['rsp_node']) == k + 2 and int(s['ref_node']) == 1
        x, h = np.asarray(s['x']), np.asarray(s['data'])
        assert np.iscomplexobj(h) and len(x) == len(h) > 100
        assert np.allclose(np.diff(x), x[1] - x[0])
        # the FRF peaks at the modes: |H| there well above its median over the band
        for f in MODES_HZ:
            near = np.abs(h[np.abs(x - f) < 1.0]).max()
            assert near > 10 * np.median(np.abs(h)), (k, f)
    # the modes: the same as the last --json line's, in order
    want = [m for m in last['modes'] if m['freq_hz'] is not None]
    assert len(modes) == len(want) >= len(MODES_HZ)
    for s, m in zip(modes, want):
        assert int(s['analysis_type']) == 2 and int(s['mode_n']) == m['mode']
        assert s['freq'] == pytest.approx(m['freq_hz'], rel=1e-5)
        assert s['modal_damp_vis'] == pytest.approx(m['damping_ratio'], rel=1e-4)
        assert len(s['r1']) == len(RESPONSES) and np.max(np.abs(s['r1'])) > 0
        assert list(s['node_nums']) == [2, 3, 4]
    for f in MODES_HZ:
        assert min(abs(s['freq'] - f) for s in modes) / f < 0.01


def test_uff_time_histories_are_an_input(record, tmp_path, capsys):
    t, u, y = record
    path = tmp_path / 'histories.unv'
    sets = []
    for node, (name, signal) in enumerate(zip(('force',) + RESPONSES, [u] + list(y.T)), 1):
        sets.append(pyuff.prepare_58(
            binary=0, func_type=1, id1=name, rsp_node=node, rsp_dir=3, ref_node=1, ref_dir=3,
            abscissa_spacing=1, abscissa_spec_data_type=17, ordinate_spec_data_type=12,
            orddenom_spec_data_type=13, data=signal.astype(float), x=t))
    pyuff.UFF(str(path)).write_sets(sets, mode='overwrite')
    # output-only by default (a UFF file has no input_torque column)
    psd = tmp_path / 'psd.uff'
    assert cm_sim(['analyze', str(path), '--response-channels', ','.join(RESPONSES),
                   '--summary', '--uff', str(psd)]) == 0
    out = capsys.readouterr().out
    assert 'at 1000 Hz' in out and 'method ssi' in out
    freqs = [float(line.split()[1]) for line in out.splitlines() if line.strip()[:1].isdigit()]
    for f in MODES_HZ:
        assert min(abs(x - f) for x in freqs) / f < 0.01, (f, freqs)
    # output-only, the UFF holds each response's PSD (function type 9, real) and the modes
    back = pyuff.UFF(str(psd))
    sets = [back.read_sets(k) for k in range(len(back.get_set_types()))]
    psds = [s for s in sets if s['type'] == 58]
    assert [int(s['func_type']) for s in psds] == [9, 9, 9]
    assert all(not np.iscomplexobj(s['data']) and np.all(np.asarray(s['data']) > 0)
               for s in psds)
    assert sum(s['type'] == 55 for s in sets) >= len(MODES_HZ)
    assert cm_sim(['analyze', str(path), '--input-channel', 'force', '--summary']) == 0
    out = capsys.readouterr().out
    assert 'method frf' in out
    freqs = [float(line.split()[1]) for line in out.splitlines() if line.strip()[:1].isdigit()]
    for f in MODES_HZ:
        assert min(abs(x - f) for x in freqs) / f < 0.01, (f, freqs)


def test_uff_bad_input_and_output_are_one_line(analysed, tmp_path, capsys):
    table, out = analysed
    if not out.exists():
        assert cm_sim(['analyze', str(table), '--input-channel', 'force', '--uff',
                       str(out)]) == 0
    capsys.readouterr()
    # a UFF file of FRFs holds no time histories
    assert cm_sim(['analyze', str(out)]) == 2
    err = capsys.readouterr().err
    assert 'no dataset-58 time histories' in err and err.count('\n') == 1
    before = table.read_bytes()
    assert cm_sim(['analyze', str(table), '--input-channel', 'force', '--uff',
                   str(table)]) == 2
    err = capsys.readouterr().err
    assert 'is the input' in err and err.count('\n') == 1
    assert table.read_bytes() == before
    assert cm_sim(['analyze', str(tmp_path / 'missing.uff')]) == 2
    assert 'no such file' in capsys.readouterr().err
