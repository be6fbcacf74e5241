"""Largest fleet this machine keeps in real time: N gearbox + diagnostics pairs at 5 kHz.

For N = 1, 2, 4, 8, 16, 32, 64, 100 (or --levels) the benchmark starts the fleet of
``cm_sim fleet`` (condition_monitoring_sim.runner.fleet_scenario: gb1..gbN,
real_time_factor 1, blocks of --block samples), by default in one node_host process
per CPU (--hosts; 0 = one process per node, the old way), each gearbox held before
its first block (pause_at_s 0). It then releases every gearbox for exactly
``--seconds`` of sim time (pause_at_s = T), so each one sends T * 5000 / block
blocks, and measures:

- start-up: wall seconds from spawning the processes until every node's services
  answer and every gearbox/vibration stream has both ends matched;
- blocks expected vs received: per gearbox, ``blocks_received`` in its
  diagnostics' status KeyValues (every vibration block the diagnostics
  accepted), with its ``time_gaps`` (missing blocks seen in the stamps) and
  analysis-queue drops; a block lost anywhere shows here;
- real-time ratio: sim seconds streamed / wall seconds taken, from the DDS
  source timestamps of each gearbox's gearbox/joint_states (one per block,
  stamped by the gearbox's process when it publishes); the worst gearbox
  counts. The largest publish-to-receive delay at this process is shown too;
- analysis backlog: the largest ``analysis_backlog_s`` (stream seconds queued for
  the analysis) any diagnostics reported during the run;
- levels: every pair's status while its stream runs (its diagnostics has taken some
  of the blocks, not all), polled every 0.2 s: one status that is not OK (a false
  alarm, STALE input, an overload warning) marks the pair, and the first such
  message is printed;
- CPU: cores used by the fleet's processes (their CPU seconds / wall seconds,
  from /proc) and the whole machine's busy fraction over the run (other work
  on the machine included), and per pair relative to the first N (the
  baseline, same process); 'probe': cores of this benchmark process itself (its
  watcher of every status and its block counter share the machine with the fleet);
- memory: resident set of the fleet's processes at the end, per pair;
- reference: the CPU of one diagnostics monitor alone in this process (ms per stream
  second, on 30 s of the fleet's gearbox 1 stream, its baseline learnt in them),
  measured before and after each N. This shared machine's speed moves by half over an
  hour, so 'pair/ref' (a pair's CPU in the fleet over that reference) is the figure that
  compares runs made at different times. 'an ms': the same figure inside the fleet, the
  mean over the pairs of each diagnostics' ``analysis_cpu_ms_per_s`` at the end (its
  analysis thread's CPU per stream second over the last 10 s of stream): against 'ref
  ms' it shows what sharing a host adds to the analysis itself.

N is kept when every block arrived, every pair reads OK, the worst ratio is >=
--min-ratio (default 0.98) and the backlog stayed <= 1 s; the sweep stops at the
first N that fails. DDS stays on this machine (LOCALHOST, random domain).

  .venv/bin/python benchmarks/bench_fleet.py [--seconds 20] [--levels 1,20,100] [--hosts 2]
"""
import argparse
import functools
import os
import random
import sys
import tempfile
import threading
import time

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 101))

from cm_base.rosenv import prepare_ros_environment  # noqa: E402

prepare_ros_environment()

SAMPLE_RATE_HZ = 5000.0
BLOCK = None  # samples per block (--block; default: the fleet's, runner.FLEET_BLOCK_S)
CLK_TCK = os.sysconf('SC_CLK_TCK')


def _descendants(pids):
    """pids and every process below them (the wheels re-exec node processes once)."""
    children = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            try:
                with open(f'/proc/{entry}/stat') as f:
                    ppid = int(f.read().rsplit(')', 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    out, todo = set(), list(pids)
    while todo:
        p = todo.pop()
        if p not in out:
            out.add(p)
            todo.extend(children.get(p, []))
    return out


def _cpu_s(pids):
    """CPU seconds (user + system) used so far by these processes."""
    total = 0.0
    for p in pids:
        try:
            with open(f'/proc/{p}/stat') as f:
                fields = f.read().rsplit(')', 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / CLK_TCK
        except (OSError, IndexError, ValueError):
            pass
    return total


def _rss_mb(pids):
    """Resident memory of these processes (MB)."""
    page = os.sysconf('SC_PAGE_SIZE')
    total = 0
    for p in pids:
        try:
            with open(f'/proc/{p}/statm') as f:
                total += int(f.read().split()[1]) * page
        except (OSError, IndexError, ValueError):
            pass
    return total / 1e6


def _machine_busy():
    """(busy, total) jiffies of the whole machine from /proc/stat."""
    with open('/proc/stat') as f:
        v = [int(x) for x in f.readline().split()[1:]]
    idle = v[3] + v[4]
    return sum(v) - idle, sum(v)


class BlockCounter:
    """Counts gbi/gearbox/joint_states (one per block) on a side node of the watcher,
    keeping each message's middleware source timestamp (the gearbox's wall clock
    when it published the block), so the gearbox's pace is measured where it is
    made, not where this loaded subscriber happens to receive it."""

    def __init__(self, node, namespaces):
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.qos import QoSProfile
        from sensor_msgs.msg import JointState
        self.lock = threading.Lock()
        self.sources_ns = {ns: [] for ns in namespaces}
        self.max_delay_s = 0.0
        # no QoS event handlers: 200 waitables would cost every wait O(n²) (as in the watcher)
        quiet = SubscriptionEventCallbacks(use_default_callbacks=False)
        for ns in namespaces:
            node.create_subscription(JointState, f'/{ns}/gearbox/joint_states',
                                     functools.partial(self._on, ns), QoSProfile(depth=1000),
                                     event_callbacks=quiet)

    def _on(self, ns, msg, info):
        src = info.get('source_timestamp') or time.time_ns()
        delay = (info.get('received_timestamp') or src) - src
        with self.lock:
            self.sources_ns[ns].append(src)
            self.max_delay_s = max(self.max_delay_s, delay * 1e-9)

    def counts(self):
        with self.lock:
            return {ns: len(a) for ns, a in self.sources_ns.items()}

    def ratio(self, ns):
        """Sim seconds per wall second over this gearbox's stream (publisher's clock)."""
        with self.lock:
            a = sorted(self.sources_ns[ns])
        if len(a) < 2 or a[-1] <= a[0]:
            return 0.0
        return (len(a) - 1) * BLOCK / SAMPLE_RATE_HZ / ((a[-1] - a[0]) * 1e-9)


def run_fleet(n, seconds, log_root, hosts=0, diag=None):
    from condition_monitoring_sim.graph import Graph, RunLog, Watcher, bring_up
    from cm_base.status import status_node
    from condition_monitoring_sim.runner import fleet_scenario, node_statuses
    sc = fleet_scenario(n, seconds, SAMPLE_RATE_HZ, 1.0,   # active, but held before block 1
                        extra_gearbox={'block_size': BLOCK, 'pause_at_s': 0.0},
                        extra_diag=diag)
    expected = int(round(seconds * SAMPLE_RATE_HZ / BLOCK))
    log = RunLog()
    epoch = float(int(time.time()))
    watcher = Watcher(sc, log, epoch)
    graph = Graph(sc, os.path.join(log_root, f'n{n}'), env=dict(os.environ), epoch_s=epoch,
                  hosts=hosts)
    namespaces = [f'gb{i}' for i in range(1, n + 1)]
    counter = BlockCounter(watcher.side_node('fleet_block_counter'), namespaces)
    try:
        t_spawn = time.monotonic()
        bring_up(sc, graph, watcher)      # lifecycle: configured, consumers first, active
        # discovery settled (this node sees both ends of every stream) before the first block
        for ns in namespaces:
            topic = f'/{ns}/gearbox/vibration'
            end = time.monotonic() + 60
            while time.monotonic() < end and not (watcher.node.count_publishers(topic) and
                                                  watcher.node.count_subscribers(topic)):
                time.sleep(0.1)
        startup_s = time.monotonic() - t_spawn
        time.sleep(2.0 + 0.02 * n)
        pids = _descendants(p.pid for p, _ in graph.procs.values())
        cpu0, (busy0, tot0), wall0 = _cpu_s(pids), _machine_busy(), time.monotonic()
        probe0 = time.process_time()      # this process: the watcher and the block counter
        # every gearbox released within one round trip (one by one, the first ones would
        # finish before the last ones start)
        released = watcher.set_parameters_all([f'{ns}/gearbox_sim' for ns in namespaces],
                                              {'pause_at_s': float(seconds)})
        refused = {p: why for p, (ok, why) in released.items() if not ok}
        if refused:
            raise RuntimeError(f'release refused: {refused}')
        def statuses():
            # the newest entry of each status series (not the whole history: polled
            # every 0.2 s, that walk grew with the run and took CPU from the fleet)
            # each node's overall status, from the newest status of each of its tasks
            with watcher.lock:
                merged = node_statuses(log)
                hws = {status_node(name): series[-1][4]
                       for name, series in log.estimates.items() if series}
            return {hws[node]: dict(st.values, level=st.level.name, message=st.message)
                    for node, st in merged.items()}
        deadline = wall0 + 3 * seconds + 30
        counts, changed = counter.counts(), time.monotonic()
        trace = {}    # 5 s slot of the run -> largest backlog any diagnostics reported in it
        live = {}     # hw -> the first status that was not OK while its stream ran

        def watch_levels():
            for hw, v in statuses().items():
                # "while its stream ran": this diagnostics has seen some blocks, not all
                if 0 < int(v.get('blocks_received', 0)) < expected and v['level'] != 'OK':
                    live.setdefault(hw, v)
        while time.monotonic() < deadline and min(counts.values()) < expected \
                and time.monotonic() - changed < 5.0:   # a stream that stopped: stop waiting
            if graph.dead():
                raise RuntimeError(f'node(s) died: {graph.dead()} (logs in {graph.log_dir})')
            time.sleep(0.2)
            watch_levels()
            now_backlog = max([0.0] + [float(v.get('analysis_backlog_s', 0.0))
                                       for v in statuses().values()])
            k = int((time.monotonic() - wall0) // 5)       # the largest per 5 s of the run
            trace[k] = max(trace.get(k, 0.0), now_backlog)
            if counter.counts() != counts:
                counts, changed = counter.counts(), time.monotonic()
        wall = time.monotonic() - wall0
        cpu1, (busy1, tot1) = _cpu_s(pids), _machine_busy()
        probe_cores = (time.process_time() - probe0) / wall
        rss_mb = _rss_mb(pids)
        # A loaded diagnostics may still be working through its reader queue: late is not
        # lost, so wait until every count is complete or has stopped growing for 4 s.

        def received():
            last = statuses()
            return tuple(int(last.get(f'gearbox_{i}', {}).get('blocks_received', 0))
                         for i in range(1, n + 1))

        seen, since, settle_end = received(), time.monotonic(), time.monotonic() + 30
        while time.monotonic() < settle_end and time.monotonic() - since < 4.0 \
                and min(seen) < expected:
            time.sleep(0.5)
            now_seen = received()
            watch_levels()       # a diagnostics still reading its (late) input
            if now_seen != seen:
                seen, since = now_seen, time.monotonic()
        time.sleep(1.5)  # the gap counters come from the analysis thread, one status later
        last = statuses()
        per = []
        for i, ns in enumerate(namespaces, 1):
            v = last.get(f'gearbox_{i}', {})
            per.append({'ns': ns, 'sent_seen': counter.counts()[ns],
                        'received': int(v.get('blocks_received', 0)),
                        'gaps': int(v.get('time_gaps', 0)),
                        'overload': int(v.get('bad_input_analysis_overload', 0)),
                        'analysis_ms': float(v.get('analysis_cpu_ms_per_s', 'nan')),
                        'level': live.get(f'gearbox_{i}', {}).get('level', 'OK'),
                        'message': live.get(f'gearbox_{i}', {}).get('message', ''),
                        'ratio': counter.ratio(ns)})
        return {'n': n, 'expected': expected, 'per': per, 'wall_s': wall,
                'fleet_cores': (cpu1 - cpu0) / wall, 'max_delay_s': counter.max_delay_s,
                'probe_cores': probe_cores,
                'machine_busy': (busy1 - busy0) / max(tot1 - tot0, 1),
                'startup_s': startup_s, 'rss_mb': rss_mb,
                'backlog_s': max(trace.values(), default=0.0),
                'backlog_trace': [trace.get(k, 0.0) for k in range(max(trace, default=-1) + 1)]}
    finally:
        graph.stop()
        watcher.close()


def reference_ms_per_s():
    """CPU ms per stream second of one default monitor over 30 s of gearbox 1's stream as
    the fleet's node sends it (defaults, seed 1), in blocks of BLOCK samples: the
    diagnostics benchmark's streaming loop, which times the monitor alone."""
    from bench_diagnostics import run_stream
    from diagnostics.monitor import ModalMonitor, MonitorConfig
    from gearbox_sim.simulator import GearboxSimulator
    sim = GearboxSimulator(sample_rate_hz=SAMPLE_RATE_HZ, seed=1)
    mon = ModalMonitor(len(sim.channel_names) - 2, True,
                       MonitorConfig(sample_rate_hz=SAMPLE_RATE_HZ))
    cpu = []
    run_stream(sim, mon, 30.0, block=BLOCK, on_result=lambda r: None, cpu=cpu)
    return cpu[0] * 1e3 / 30.0


def main():
    global BLOCK
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=20.0, help='sim (= wall) seconds per N')
    ap.add_argument('--max-n', type=int, default=100)
    ap.add_argument('--levels', help='comma-separated N to run instead of the sweep')
    ap.add_argument('--min-ratio', type=float, default=0.98)
    from condition_monitoring_sim.runner import FLEET_BLOCK_S
    fleet_block = int(round(FLEET_BLOCK_S * SAMPLE_RATE_HZ))
    ap.add_argument('--block', type=int, default=fleet_block,
                    help=f"samples per block (default {fleet_block}, a fleet's {FLEET_BLOCK_S:g} s)")
    ap.add_argument('--hosts', type=int, default=os.cpu_count() or 1,
                    help='node_host processes (default: one per CPU); 0 = one process per node')
    ap.add_argument('--diag-param', action='append', metavar='KEY=VALUE',
                    help='diagnostics parameter for every pair (e.g. hop_s=2); repeatable')
    args = ap.parse_args()
    from cm_base.errors import CliError
    from condition_monitoring_sim.runner import param_assignments
    try:
        diag, _ = param_assignments(args.diag_param, '--diag-param')
    except CliError as exc:
        ap.error(str(exc))
    if args.block < 1 or args.hosts < 0 or args.seconds <= 0:
        ap.error('--block must be >= 1, --hosts >= 0 and --seconds > 0')
    BLOCK = args.block
    levels = [int(x) for x in args.levels.split(',')] if args.levels else \
        [n for n in (1, 2, 4, 8, 16, 32, 64, 100) if n <= args.max_n] or [1]
    rows, best, base = [], 0, None
    with tempfile.TemporaryDirectory(prefix='bench_fleet_') as tmp:
        for n in levels:
            print(f'N = {n}: {args.seconds:.0f} s at {SAMPLE_RATE_HZ:.0f} Hz ...', file=sys.stderr,
                  flush=True)
            ref = reference_ms_per_s()
            r = run_fleet(n, args.seconds, tmp, hosts=args.hosts, diag=diag)
            r['ref_ms'] = (ref + reference_ms_per_s()) / 2.0
            received = sum(p['received'] for p in r['per'])
            lost = sum(p['gaps'] + p['overload'] for p in r['per'])
            worst = min(p['ratio'] for p in r['per'])
            not_ok = [p['ns'] for p in r['per'] if p['level'] != 'OK']
            for p in [p for p in r['per'] if p['level'] != 'OK'][:3]:
                print(f"  {p['ns']}: {p['level']} {p['message']}", file=sys.stderr)
            r.update(received=received, lost=lost, worst=worst, not_ok=not_ok,
                     ok=(all(p['received'] == r['expected'] for p in r['per']) and lost == 0
                         and worst >= args.min_ratio and not not_ok and r['backlog_s'] <= 1.0))
            per_pair = r['fleet_cores'] / n
            base = base or per_pair
            r['per_pair_vs_1'] = per_pair / base
            r['pair_vs_ref'] = per_pair * 1e3 / r['ref_ms']
            r['analysis_ms'] = sum(p['analysis_ms'] for p in r['per']) / n
            rows.append(r)
            print('  largest analysis backlog per 5 s of the run (s): '
                  + ' '.join(f'{b:.1f}' for b in r['backlog_trace']), file=sys.stderr)
            print(f"  received {[p['received'] for p in r['per']]} of {r['expected']} each, "
                  f"ratios {[round(p['ratio'], 3) for p in r['per']]}"
                  + (f", not OK: {not_ok}" if not_ok else ''), file=sys.stderr)
            if not r['ok']:
                break
            best = n
    how = f"{args.hosts} node_host process(es)" if args.hosts else 'one process per node'
    print(f"fleet benchmark: gearbox + diagnostics pairs at {SAMPLE_RATE_HZ:.0f} Hz, blocks of "
          f"{BLOCK}, {args.seconds:.0f} s each, real_time_factor 1, {how}, {os.cpu_count()} CPUs"
          + (f", diagnostics {' '.join(f'{k}={v}' for k, v in diag.items())}" if diag else ''))
    print(f"{'N':>3} {'start s':>7} {'blocks expected':>15} {'received':>9} {'lost':>5} "
          f"{'not OK':>6} {'worst RT':>8} {'backlog s':>9} {'cores':>6} {'per pair vs first':>17} "
          f"{'busy':>5} {'probe':>5} {'MB/pair':>7} {'delay s':>7} {'ref ms':>6} {'pair/ref':>8} "
          f"{'an ms':>6}"
          f"  verdict")
    for r in rows:
        print(f"{r['n']:>3} {r['startup_s']:>7.1f} {r['expected'] * r['n']:>15} "
              f"{r['received']:>9} {r['lost']:>5} {len(r['not_ok']):>6} {r['worst']:>8.3f} "
              f"{r['backlog_s']:>9.2f} {r['fleet_cores']:>6.2f} {r['per_pair_vs_1']:>17.2f} "
              f"{100 * r['machine_busy']:>4.0f}% {r['probe_cores']:>5.2f} {r['rss_mb'] / r['n']:>7.1f} "
              f"{r['max_delay_s']:>7.2f} {r['ref_ms']:>6.2f} {r['pair_vs_ref']:>8.2f} "
              f"{r['analysis_ms']:>6.2f}"
              f"  {'real time' if r['ok'] else 'FAILS'}")
    if rows and rows[-1]['ok']:
        print(f'largest N kept in real time: >= {best} (every N tried passed)')
    else:
        print(f'largest N kept in real time with no dropped blocks, all OK: {best}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
