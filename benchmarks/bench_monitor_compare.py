"""One monitor's CPU per stream second, this tree against another checkout, alternated.

The machine is shared and its speed moves by half over an hour, so an absolute ms/s
figure says little across runs: this benchmark feeds the very same stream (gearbox 1,
seed 1, the fleet's 0.25 s blocks, simulated once by this tree) to one default monitor of
each tree in turn, each in a fresh subprocess whose PYTHONPATH points at that tree, and
prints every run, the best and the median of each and their ratios. The figure is the
bench_fleet reference's (the CPU of this thread inside ``ModalMonitor.add``, per stream
second, from the stream's start: the learning included). Then the median of each stage
(benchmarks/monitor_stages.py; a stage includes the stages it calls) and whether the two
trees' windows agree: their end times and their modes' frequencies.

  ./run python benchmarks/bench_monitor_compare.py --ref /tmp/ref82 [--seconds 30] [--repeats 3]

(``git worktree add /tmp/ref82 82b9cfa`` makes such a checkout.)
"""
import argparse
import collections
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

SAMPLE_RATE_HZ = 5000.0
HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def make_stream(path: str, seconds: float, block: int) -> None:
    """Simulate gearbox 1 (seed 1) for ``seconds`` (s) in blocks of ``block`` samples and
    save the blocks (time column first) to ``path`` (.npy, (blocks, block, columns))."""
    from gearbox_sim.simulator import GearboxSimulator
    sim = GearboxSimulator(sample_rate_hz=SAMPLE_RATE_HZ, seed=1)
    n = int(round(seconds * SAMPLE_RATE_HZ / block))
    np.save(path, np.stack([sim.step(block) for _ in range(n)]))


def worker(path: str) -> None:
    """Feed the saved blocks to one default monitor of the tree on PYTHONPATH; print
    {'ms_per_s': CPU ms per stream second, 'stages': ms/s of each stage it has
    (monitor_stages), 'windows': [window end (s), mode frequencies (Hz)] per window,
    'module': where the monitor came from}."""
    import diagnostics.monitor as dm
    from monitor_stages import time_stages
    blocks = np.load(path)
    # numpy.random's first generator costs ~30 ms of set-up; every process that also
    # simulates the stream (bench_fleet's reference, a node_host with gearboxes) has paid
    # it before its monitors run
    np.random.default_rng(0)
    mon = dm.ModalMonitor(blocks.shape[2] - 2, True, dm.MonitorConfig(sample_rate_hz=SAMPLE_RATE_HZ))
    stage_s = collections.Counter()
    labels = time_stages(mon, stage_s)
    spent, windows = 0.0, []
    for b in blocks:
        t0 = time.thread_time()
        out = mon.add(b[:, 1:], b[0, 0])
        spent += time.thread_time() - t0
        windows += [[r.t_end_s, [m.freq_hz for m in r.modes]] for r in out]
    seconds = blocks.shape[0] * blocks.shape[1] / SAMPLE_RATE_HZ
    print(json.dumps({'ms_per_s': 1e3 * spent / seconds, 'module': dm.__file__,
                      'stages': {k: 1e3 * stage_s[k] / seconds for k in labels},
                      'windows': windows}))


def agreement(a: list, b: list) -> str:
    """Whether two runs' windows (worker's 'windows') agree: the windows ending at the
    same times, those holding as many modes, the largest relative frequency difference
    between their modes (in order), in words."""
    same_t = len(a) == len(b) and all(abs(x[0] - y[0]) < 1e-9 for x, y in zip(a, b))
    pairs = [(x[1], y[1]) for x, y in zip(a, b) if len(x[1]) == len(y[1])]
    rel = max((abs(f - g) / g for fa, fb in pairs for f, g in zip(fa, fb)), default=0.0)
    return (f'{len(a)} / {len(b)} windows ({"the same" if same_t else "NOT the same"} '
            f'end times), {len(pairs)} with as many modes, modes within {rel:.1e} '
            f'(relative) of each other')


def run_tree(tree: str, path: str) -> dict:
    """One worker run with ``tree`` first on the import path: its printed dict."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([tree, os.path.join(HERE, 'benchmarks')]),
               OMP_NUM_THREADS='1', OPENBLAS_NUM_THREADS='1')
    out = subprocess.run([sys.executable, os.path.abspath(__file__), '--worker', path],
                         env=env, capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    if not os.path.realpath(res['module']).startswith(os.path.realpath(tree) + os.sep):
        raise SystemExit(f'bench_monitor_compare: {tree} imported {res["module"]}')
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--ref', help='the other checkout (its root directory)')
    ap.add_argument('--seconds', type=float, default=30.0, help='stream seconds (default 30)')
    ap.add_argument('--repeats', type=int, default=3, help='alternations (default 3)')
    ap.add_argument('--block', type=int, default=1250, help='samples per block (default 1250)')
    ap.add_argument('--worker', help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        worker(a.worker)
        return 0
    if not a.ref or not os.path.isfile(os.path.join(a.ref, 'diagnostics', 'monitor.py')):
        print('bench_monitor_compare: --ref must name a checkout holding diagnostics/monitor.py',
              file=sys.stderr)
        return 2
    if a.seconds <= 0 or a.repeats < 1 or a.block < 1:
        print('bench_monitor_compare: --seconds > 0, --repeats >= 1, --block >= 1',
              file=sys.stderr)
        return 2
    trees = {'this tree': HERE, 'ref': os.path.abspath(a.ref)}
    runs = {k: [] for k in trees}
    stages = {k: [] for k in trees}
    windows = {}
    with tempfile.TemporaryDirectory(prefix='bench_compare_') as tmp:
        path = os.path.join(tmp, 'stream.npy')
        make_stream(path, a.seconds, a.block)
        for r in range(a.repeats):
            for name in ('ref', 'this tree'):        # the reference first in every pair
                res = run_tree(trees[name], path)
                runs[name].append(res['ms_per_s'])
                stages[name].append(res['stages'])
                windows[name] = res['windows']
            print(f'run {r + 1}: ref {runs["ref"][-1]:.2f} ms/s, this tree '
                  f'{runs["this tree"][-1]:.2f} ms/s, ratio '
                  f'{runs["this tree"][-1] / runs["ref"][-1]:.3f}', flush=True)
    med = {k: float(np.median(v)) for k, v in runs.items()}
    low = {k: float(np.min(v)) for k, v in runs.items()}
    ratios = [o / r for o, r in zip(runs['this tree'], runs['ref'])]
    # the least disturbed run of each (a shared machine only ever adds time) and the median
    print(f'one monitor, {a.seconds:g} s of gearbox 1 in {a.block}-sample blocks, '
          f'{a.repeats} runs each: ref ({trees["ref"]}) best {low["ref"]:.2f} / median '
          f'{med["ref"]:.2f} ms/s, this tree best {low["this tree"]:.2f} / median '
          f'{med["this tree"]:.2f} ms/s; ratio of the best {low["this tree"] / low["ref"]:.3f}, '
          f'of the medians {med["this tree"] / med["ref"]:.3f} (per pair {min(ratios):.3f}-'
          f'{max(ratios):.3f})')
    # each stage's median (ms/s); '-' where the reference has no such stage
    print(f"{'stage':<18}{'ref':>10}{'this tree':>11}")
    for label in dict.fromkeys(k for name in ('ref', 'this tree') for r in stages[name] for k in r):
        med_s = [np.median([r[label] for r in stages[n]]) if label in stages[n][0] else None
                 for n in ('ref', 'this tree')]
        print(f'{label:<18}' + ''.join(f'{"-" if m is None else f"{m:.2f}":>{w}}'
                                       for m, w in zip(med_s, (10, 11))))
    print('results: ' + agreement(windows['ref'], windows['this tree']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
