"""cm_sim fleet-analyze: a Dask LocalCluster (2 worker processes) gives the same result as
the sequential loop, finds the cracked machine and no healthy one; a corrupt bag, a
file that is not a bag and an unfinished bag in the input are reported by name and do
not stop the run; CLI errors are one line, exit 2.

Bags: real MCAP files written by recording.writer's BagWriter from gearbox_sim's
simulator (benchmarks/bench_fleet_analyze.py's writer), 20 s at 1 kHz, spread over
weeks; gb2's sun-planet-1 mesh loses stiffness from bag to bag.
"""
import importlib.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from diagnostics import fleet

HERE = os.path.dirname(os.path.abspath(__file__))
DAY_S = 86400.0
SETTINGS = fleet.FleetSettings(window_s=8.0, nperseg=1024, baseline_windows=5, chunk_s=10.0)


def _bench():
    spec = importlib.util.spec_from_file_location(
        'bench_fleet_analyze', os.path.join(HERE, '..', 'benchmarks', 'bench_fleet_analyze.py'))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    bench = _bench()
    d = tmp_path_factory.mktemp('fleet')
    paths, keep = [], []
    factors = {'gb1': (1.0, 1.0, 1.0), 'gb2': (1.0, 0.9, 0.85), 'gb3': (1.0, 1.0, 1.0)}
    for m, fs in factors.items():
        for b, factor in enumerate(fs):
            p = str(d / f'{m}_{b}.mcap')
            bench.write_gearbox_bag(p, m, bench.T0_S + 10 * b * DAY_S + 3600 * int(m[-1]), 20.0,
                                    mesh_factor=factor, seed=100 * int(m[-1]) + b)
            paths.append(p)
    unfinished = str(d / 'gb3_3_unfinished.mcap')   # a recorder killed after its last flush
    keep.append(bench.write_gearbox_bag(unfinished, 'gb3', bench.T0_S + 30 * DAY_S, 20.0,
                                        seed=303, finish=False))
    corrupt = str(d / 'corrupt.mcap')               # MCAP magic, then garbage
    with open(paths[0], 'rb') as f:
        head = f.read(4096)
    with open(corrupt, 'wb') as f:
        f.write(head[:8] + np.random.default_rng(1).bytes(4000))
    notabag = str(d / 'notes.mcap')
    with open(notabag, 'w') as f:
        f.write('not a bag\n')
    yield {'good': paths, 'unfinished': unfinished, 'corrupt': corrupt, 'notabag': notabag,
           'all': paths + [unfinished, corrupt, notabag]}
    del keep


@pytest.fixture(scope='module')
def sequential(bags):
    return fleet.analyse_fleet(bags['all'], SETTINGS)


def _cli(*args, env=None):
    cm_sim = os.path.join(os.path.dirname(sys.executable), 'cm_sim')   # the installed entry point
    return subprocess.run([cm_sim, *args],
                          capture_output=True, text=True, timeout=120,
                          env=None if env is None else {**os.environ, **env})


# Dask worker processes run with one BLAS thread (distributed's pre-spawn environment);
# the sequential run compared bit for bit with them does too (a multi-threaded BLAS
# changes the last bits of the eigen-solutions, not the tables).
ONE_BLAS_THREAD = {v: '1' for v in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS',
                                    'MKL_NUM_THREADS')}
CLI_SETTINGS = ['--window-s', '8', '--nperseg', '1024', '--baseline-windows', '5',
                '--chunk-s', '10']


@pytest.fixture(scope='module')
def sequential_cli(bags, tmp_path_factory):
    """cm_sim fleet-analyze --workers 0 (sequential, one BLAS thread): (stdout, JSON,
    stderr, image path)."""
    d = tmp_path_factory.mktemp('cli')
    out, img = d / 'fleet.json', d / 'fleet.png'
    good = os.path.join(os.path.dirname(bags['corrupt']), 'gb*_?.mcap')   # a glob
    r = _cli('fleet-analyze', good, bags['unfinished'], bags['corrupt'], bags['notabag'],
             '--workers', '0', *CLI_SETTINGS, '--json', str(out), '--image', str(img),
             env=ONE_BLAS_THREAD)
    assert r.returncode == 0, r.stderr
    return r.stdout, json.loads(out.read_text()), r.stderr, img


def test_cluster_matches_sequential_and_finds_the_crack(bags, sequential, sequential_cli,
                                                       tmp_path):
    # a LocalCluster of 2 worker processes on 127.0.0.1, used by the CLI via --scheduler
    cluster, client = fleet.local_cluster(2)
    try:
        assert len(client.scheduler_info()['workers']) == 2
        out = tmp_path / 'cluster.json'
        good = os.path.join(os.path.dirname(bags['corrupt']), 'gb*_?.mcap')
        r = _cli('fleet-analyze', good, bags['unfinished'], bags['corrupt'], bags['notabag'],
                 '--scheduler', cluster.scheduler_address, *CLI_SETTINGS, '--json', str(out))
        assert r.returncode == 0, r.stderr
        # and from this process's own client, in a different input order
        paths = sorted(bags['all'], reverse=True)
        direct = fleet.analyse_fleet(paths, SETTINGS, client)
    finally:
        client.close()
        cluster.close()
    # bit for bit the sequential run with the same BLAS threads (the CLI's --workers 0)
    assert r.stdout == sequential_cli[0]
    assert json.loads(out.read_text()) == sequential_cli[1]
    # the same table as the sequential loop in this (multi-threaded BLAS) process
    assert fleet.format_tables(direct) == fleet.format_tables(sequential)
    by = {m['machine']: m for m in sequential['machines']}
    assert sorted(by) == ['gb1', 'gb2', 'gb3']
    # the cracked machine alarms in its cracked bags, the healthy ones never
    assert [m for m in by if by[m]['alarms']] == ['gb2']
    assert {os.path.basename(a['bag']) for a in by['gb2']['alarms']} == {'gb2_1.mcap',
                                                                         'gb2_2.mcap'}
    # drift per day: gb2's mesh-dominated mode falls by ~ -1.5 % over 20 days
    drift = min(d['drift_percent_per_day'] for d in by['gb2']['modes'])
    assert -0.2 < drift < -0.03
    for m in ('gb1', 'gb3'):
        assert all(abs(d['drift_percent_per_day']) < 0.01 for d in by[m]['modes'])
    # windows ordered in time across bags and chunks, none twice
    for m in by.values():
        t = [s['t_end_s'] for s in m['series']]
        assert np.all(np.diff(t) > 0) and len(t) == m['windows']


def test_bad_bags_are_reported_by_name_and_do_not_stop_the_run(bags, sequential):
    failed = {f['path']: f['error'] for f in sequential['failed']}
    assert set(failed) == {bags['corrupt'], bags['notabag']}
    recovered = [r for r in sequential['recovered'] if r['path'] == bags['unfinished']]
    assert recovered and 'unfinished' in recovered[0]['recovery']
    gb3 = next(m for m in sequential['machines'] if m['machine'] == 'gb3')
    assert bags['unfinished'] in gb3['bags'] and len(gb3['bags']) == 4
    text = fleet.format_tables(sequential)
    for p in (bags['corrupt'], bags['notabag']):
        assert f'FAILED {p}:' in text


def test_cli_output_json_and_image(sequential, sequential_cli):
    stdout, got, stderr, img = sequential_cli
    assert stdout == fleet.format_tables(sequential)
    assert [m['machine'] for m in got['machines']] == ['gb1', 'gb2', 'gb3']
    assert [len(m['alarms']) > 0 for m in got['machines']] == [False, True, False]
    assert img.stat().st_size > 10000 and img.read_bytes()[:4] == b'\x89PNG'
    assert 'analyse' in stderr and 'inspect' in stderr    # each pass's finished bar


@pytest.mark.parametrize('args, text', [
    (['/no/such/bag.mcap'], 'no such path: /no/such/bag.mcap'),
    (['/no/such/*.mcap'], 'no such path: /no/such/*.mcap'),
    (['--chunk-s', '-1', HERE], 'chunk_s must be a positive number'),
])
def test_cli_errors_are_one_line_exit_2(args, text):
    r = _cli('fleet-analyze', *args)
    assert r.returncode == 2
    assert r.stderr.strip().count('\n') == 0 and text in r.stderr, r.stderr


def test_gaps_are_gaps_in_a_fleet_record(bags):
    """0.5 % NaN samples in one channel and 2 % of the blocks lost (diagnostics/record.py's rule,
    as cm_sim analyze): analysed, not refused, at the record's true rate, with the clean
    record's baseline; before, fleet.run_monitor refused any NaN and took rows over span
    as the rate (2 % of rows lost read every frequency 2 % low)."""
    topic = '/gb1/gearbox/vibration'
    data, names, _, block_id = fleet.read_stream(bags['good'][0], topic)
    _, clean = fleet.run_monitor(data, names, SETTINGS, block_id=block_id)
    rng = np.random.default_rng(5)
    bad = data.copy()
    nan_rows = rng.choice(len(bad), len(bad) // 200, replace=False)
    bad[nan_rows, names.index('sun')] = np.nan
    lost = rng.choice(block_id.max() + 1, (block_id.max() + 1) // 50, replace=False)
    kept = ~np.isin(block_id, lost)           # 2 % of the blocks lost on the way
    windows, gappy = fleet.run_monitor(bad[kept], names, SETTINGS, block_id=block_id[kept])
    assert clean and gappy and windows, (clean, gappy)
    # every mode of the clean baseline is there (the gappy one may also hold the model's
    # 249.9 Hz mode, a true one): a 2 % rate error would move each by 2 %, gaps far less
    for f in clean:
        assert min(abs(g / f - 1.0) for g in gappy) < 0.005, (clean, gappy)
