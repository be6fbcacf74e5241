"""``cm_sim fleet-analyze`` on 50 recorded bags: Dask LocalCluster with 1, 2, 4 workers
against the sequential loop (diagnostics.fleet with no client), in the same run.

The bags are made without ROS nodes: gearbox_sim's simulator core produces the
sample blocks and recording.writer's BagWriter writes them on the recorder's topic
layout (/<machine>/gearbox/vibration, Float64MultiArray labelled tables, log time =
the block's last sample time), one bag per machine per recording day. Machines
gb1..gb5, 10 bags each over six weeks; gb2 and gb4 get a crack on the sun-planet-1
mesh whose depth grows across their bags (mesh stiffness factor 1 -> 0.85; the
seed paper's Table 2 crack is 0.8). Bags are cached under benchmarks/results/
(git-ignored); --regenerate makes them again.

Printed: wall time per configuration and its ratio to the sequential loop, and
whether each configuration's result (every window of every machine, every number)
is identical to the sequential one; this process uses one BLAS thread, as Dask
workers do, so that the arithmetic is the same.

  ./run python benchmarks/bench_fleet_analyze.py [--workers 1,2,4] [--seconds 30]
"""
import argparse
import json
import os
import sys
import time

# One BLAS thread in this process, as distributed gives each worker process
# (distributed.nanny.pre-spawn-environ): the sequential loop does the same arithmetic
# as a worker, so results can be compared bit for bit (a multi-threaded BLAS changes
# the last bits of the eigen-solutions). Set before numpy is imported.
for _var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_var] = '1'

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..'))

HERE = os.path.dirname(os.path.abspath(__file__))
CACHE = os.path.join(HERE, 'results', 'fleet_bags')
T0_S = 1_780_000_000.0          # 2026-05-28, start of the recorded period
DAY_S = 86400.0


def write_gearbox_bag(path, machine, t0_s, duration_s, sample_rate_hz=1000.0,
                      mesh_factor=1.0, seed=0, block_s=0.1, finish=True):
    """A bag as the recorder writes it for one gearbox: /<machine>/gearbox/vibration
    blocks of ``block_s`` starting at ROS time ``t0_s``; sun-planet-1 mesh stiffness
    ``mesh_factor``. ``finish=False`` leaves the file unfinished (flushed, no summary),
    as a killed recorder does; the writer is returned then (keep it referenced)."""
    from cm_base.messages import table_to_msg
    from gearbox_sim.simulator import GearboxSimulator
    from recording.writer import BagWriter
    sim = GearboxSimulator(sample_rate_hz=sample_rate_hz, seed=seed, noise_rel=0.01)
    factors = np.ones(sim.params.n_meshes)
    factors[0] = mesh_factor
    sim.set_mesh_factors(factors)
    n = int(round(block_s * sample_rate_hz))
    topic = f'/{machine}/gearbox/vibration'
    writer = BagWriter(path)
    for _ in range(int(round(duration_s / block_s))):
        block = sim.step(n)
        block[:, 0] += t0_s
        writer.write_message(topic, table_to_msg(block, sim.channel_names),
                             log_time_ns=int(round(block[-1, 0] * 1e9)))
    if not finish:
        writer.flush()
        return writer
    writer.close()
    return None


def fleet_plan(machines=5, bags_per_machine=10, cracked=(2, 4), days=42.0, final_factor=0.85):
    """(file name, machine, t0_s, mesh factor, seed) of each bag; cracks start growing
    after a machine's first two (healthy) bags."""
    rng = np.random.default_rng(12)
    out = []
    for m in range(1, machines + 1):
        for b in range(bags_per_machine):
            t0 = T0_S + b * days / (bags_per_machine - 1) * DAY_S + rng.uniform(0, 6 * 3600)
            grow = max(0.0, (b - 1) / (bags_per_machine - 2)) if m in cracked else 0.0
            out.append((f'gb{m}_{b:02d}.mcap', f'gb{m}', t0, 1.0 - (1.0 - final_factor) * grow,
                        1000 * m + b))
    return out


def make_fleet(folder, duration_s, sample_rate_hz, regenerate=False, **plan_kw):
    """Write (or reuse) the fleet's bags; returns their paths."""
    os.makedirs(folder, exist_ok=True)
    stamp = os.path.join(folder, 'plan.json')
    plan = fleet_plan(**plan_kw)
    key = {'plan': plan, 'duration_s': duration_s, 'sample_rate_hz': sample_rate_hz}
    paths = [os.path.join(folder, p[0]) for p in plan]
    if not regenerate and os.path.exists(stamp):
        with open(stamp) as f:
            if json.load(f) == json.loads(json.dumps(key)) and all(map(os.path.exists, paths)):
                return paths
    for (name, machine, t0, factor, seed), path in zip(plan, paths):
        write_gearbox_bag(path, machine, t0, duration_s, sample_rate_hz, factor, seed)
    with open(stamp, 'w') as f:
        json.dump(key, f)
    return paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split('\n\n', 1)[1])
    ap.add_argument('--workers', default='1,2,4', help='LocalCluster sizes (default 1,2,4)')
    ap.add_argument('--seconds', type=float, default=30.0, help='length of each bag (s)')
    ap.add_argument('--sample-rate-hz', type=float, default=1000.0)
    ap.add_argument('--regenerate', action='store_true')
    args = ap.parse_args(argv)
    from diagnostics import fleet
    t = time.perf_counter()
    paths = make_fleet(CACHE, args.seconds, args.sample_rate_hz, args.regenerate)
    print(f'{len(paths)} bags of {args.seconds:g} s at {args.sample_rate_hz:g} Hz in {CACHE} '
          f'({time.perf_counter() - t:.1f} s to make or check)')
    print(f'{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (shared machine: '
          f'ratios move with it)')
    settings = fleet.FleetSettings(window_s=10.0, nperseg=1024)
    fleet.warm_up()          # the loop's imports are not timed either
    t = time.perf_counter()
    ref = fleet.analyse_fleet(paths, settings)
    seq_s = time.perf_counter() - t
    print(f'{"sequential loop":<22} {seq_s:7.2f} s   1.00x')
    for n in [int(x) for x in args.workers.split(',') if x.strip()]:
        t = time.perf_counter()
        cluster, client = fleet.local_cluster(n)
        try:
            client.run(fleet.warm_up)   # worker start and imports, timed apart
            start_s = time.perf_counter() - t
            t = time.perf_counter()
            got = fleet.analyse_fleet(paths, settings, client)
            wall = time.perf_counter() - t
        finally:
            client.close()
            cluster.close()
        same = 'identical' if got == ref else 'DIFFERENT'
        print(f'{f"dask, {n} worker(s)":<22} {wall:7.2f} s   {seq_s / wall:.2f}x the loop\'s '
              f'speed   result {same}   (+{start_s:.1f} s cluster start and imports)')
    flagged = [m['machine'] for m in ref['machines'] if m['alarms']]
    print(f'machines with alarms: {", ".join(flagged) or "none"} (cracked: gb2, gb4)')
    sys.stdout.write(fleet.format_tables(ref))
    return 0


if __name__ == '__main__':
    sys.exit(main())
