"""``cm_sim run``, ``cm_sim report`` and ``cm_sim fleet``: whole-graph scenarios.

run     runs a scenario file (library name or path) as real node processes on
        sim time, prints progress and a summary table, records to bags/ and
        writes a report image beside the recording.
report  makes the report image from any recording.
fleet   runs N namespaced gearbox + diagnostics pairs and prints each status.
"""
import json
import os
import sys

from cm_base.errors import CliError
from cm_base.paths import check_output, open_output, path_problem
from cm_base.plugins import RECORDER, NodePlugin, PluginError, load_plugins, plugin
from cm_base.status import MODAL_TRACKING, merge_by_node, status_kind, status_node
from condition_monitoring_sim.graph import run_scenario
from condition_monitoring_sim.report import make_report
from condition_monitoring_sim.scenario import (NodeSpec, Scenario, ScenarioError, list_scenarios,
                                               load_scenario)
from condition_monitoring_sim.summary import format_summary, summarise
from compactor_sim.run_summary import STATE_TOPIC
from diagnostics.run_summary import TRUTH_TOPIC, modes_of
from recording.errors import BagError


def _cli_error(exc):
    return CliError(str(exc))


def progress_printer(duration_s, stream=None):
    """A progress callback printing one status line (rewritten in place on a terminal)."""
    stream = stream or sys.stderr
    tty = stream.isatty()

    def show(t, wall, watcher):
        parts = [f'sim {t:6.1f}/{duration_s:.0f} s', f'wall {wall:5.1f} s']
        with watcher.lock:
            for node, st in sorted(node_statuses(watcher.log).items()):
                parts.append(f'{node} {st.level.name}')
            for ns, series in sorted(watcher.log.tables.get(STATE_TOPIC, {}).items()):
                doc = series[-1][1].get('degree_of_compaction') if series else None
                if doc is not None:
                    parts.append(f'{ns or "compactor"} {100 * doc:.1f} %')
        line = ' | '.join(parts)
        if tty:
            stream.write('\r' + line[:150].ljust(150))
        else:
            stream.write(line + '\n')
        stream.flush()

    show.finish = (lambda: (stream.write('\n'), stream.flush())) if tty else (lambda: None)
    return show


def run_and_summarise(scenario, out_dir='bags', record=True, report=True, quiet=False,
                      wall_limit_s=None):
    """Run a Scenario, print the summary, make the report; return the summary dict."""
    show = None if quiet else progress_printer(scenario.duration_s)
    if not quiet:
        print(f'running scenario {scenario.name}: {scenario.description}', file=sys.stderr)
    log = run_scenario(scenario, out_dir=out_dir, record=record, progress=show,
                       wall_limit_s=wall_limit_s)
    if show:
        show.finish()
    summary = summarise(scenario, log)
    if record and report and log.bag and os.path.exists(log.bag):
        try:
            summary['report'] = make_report(log.bag, os.path.splitext(log.bag)[0] + '_report.png')
        except Exception as exc:  # the run's numbers stand without the picture
            summary['report_error'] = f'{type(exc).__name__}: {exc}'
    text = format_summary(summary)
    if summary.get('report'):
        text += f"\nreport: {summary['report']}"
    if summary.get('report_error'):
        text += f"\nreport not made: {summary['report_error']}"
    summary['text'] = text
    return summary


def _run(args):
    if args.list:
        for name in list_scenarios():
            sc = load_scenario(name)
            print(f'{name:24s} {sc.duration_s:6.0f} s  {sc.description}')
        return 0
    if not args.scenario:
        raise _cli_error('name a scenario (cm_sim run --list shows them)')
    if args.json:   # refused before the run, not after it
        check_output(args.json, [args.scenario])
    try:
        sc = load_scenario(args.scenario)
        sc.apply_overrides(args.duration, args.real_time_factor)
        summary = run_and_summarise(sc, out_dir=args.output, record=not args.no_record,
                                    report=not args.no_report)
    except ScenarioError as exc:
        raise _cli_error(exc) from None
    print_summary(summary, args.json, [args.scenario])
    return 0


def print_summary(summary, json_path=None, inputs=()):
    """Print a run's summary table; with ``json_path`` also write its numbers as JSON
    (never onto one of ``inputs``: PathError)."""
    print(summary['text'])
    if json_path:
        with open_output(json_path, inputs) as f:
            json.dump({k: v for k, v in summary.items() if k != 'text'}, f, indent=1, default=str)


def _report(args):
    out = args.output or os.path.splitext(args.bag.rstrip('/'))[0] + '_report.png'
    problem = path_problem(args.bag)
    if problem:
        raise _cli_error(problem)
    try:   # make_report refuses an output that is the bag (PathError: exit 2)
        path = make_report(args.bag, out)
    except (OSError, ValueError, BagError) as exc:
        raise _cli_error(exc) from None
    print(path)
    return 0


# Stream seconds per gearbox message in a fleet: every message costs its publisher, DDS,
# the executor and the analysis queue the same whatever its length; 25-pair hosts used
# 0.47-0.54 core with 0.25 s blocks against 0.62-0.75 with 0.1 s (runs alternated).
FLEET_BLOCK_S = 0.25
# golden-ratio fraction: pair i's hop phase is frac(i * φ⁻¹) of FLEET_PHASE_CYCLES steady
# cycles, spread evenly over any run of consecutive pairs (whichever host holds them).
# Once its window is full (10 s) a pair fits its long window at every hop until its
# baseline's 8 windows are in, against one in 3 once steady, and its first 3 fits cover
# every sub-band. 30 fleet monitors' peak 2 s load over their steady load (measured at 50-62 s
# of stream): 1.79x with phases over three cycles (9 hops), 1.38x over six (18 hops, up
# to 15 s at 5 kHz); at three a 100-pair fleet reached 1.0 s of backlog while learning
_PHASE_STEP = (5 ** 0.5 - 1) / 2
FLEET_PHASE_CYCLES = 6


# a fleet pair: the simulator and the analysis watching it (their plugins give the
# executables, node names and defaults; cm_base.plugins)
FLEET_PAIR = ('gearbox_sim', 'diagnostics')


def fleet_plugins() -> tuple[NodePlugin, NodePlugin, NodePlugin | None]:
    """The plugins of a fleet's simulator, its analysis and the recorder (the first
    plugin with the recorder role; None when none is installed)."""
    recorder = next((p for p in load_plugins().values() if p.role == RECORDER), None)
    return plugin(FLEET_PAIR[0]), plugin(FLEET_PAIR[1]), recorder


def _spec(p, namespace, params):
    """A NodeSpec of plugin ``p``'s node, named as its table."""
    return NodeSpec(p.executable, p.table.node, namespace, params)


def fleet_hop_phase(i, steady_hops):
    """Diagnostics ``hop_phase`` of pair i (hops, in [0, FLEET_PHASE_CYCLES·steady_hops)):
    gearboxes released together stream in lockstep, and monitors with one phase would fit
    in the same instant (the host's analysis queues them: a backlog every hop) and learn
    in the same seconds; distinct phases spread them. Its steady long fits fall at its
    phase modulo steady_hops, spread evenly over the cycle too."""
    span = FLEET_PHASE_CYCLES * steady_hops
    return round((i * _PHASE_STEP) % 1.0 * span, 4) % span


def fleet_scenario(n_gearboxes, duration_s, sample_rate_hz=None, real_time_factor=1.0,
                   extra_gearbox=None, extra_diag=None, record=False, per_gearbox=None):
    """N namespaced gearbox + diagnostics pairs (gb1 ... gbN), each its own hardware_id.

    Pair i runs ``gbi/gearbox_sim`` (seed i) and ``gbi/diagnostics`` (hardware_id
    ``gearbox_<i>``); relative topic names keep each diagnostics on its own
    gearbox's ``gbi/gearbox/vibration``. ``extra_gearbox`` / ``extra_diag`` are
    parameters for every pair, ``per_gearbox`` = {i: {param: value}} for
    gearbox i only (e.g. a crack on one machine from the start). Wall-time
    pacing (no /clock): the pairs are independent machines. The gearboxes send
    FLEET_BLOCK_S blocks (a ``block_size`` in ``extra_gearbox`` overrides it): a lone
    gearbox's 100-sample blocks are 50 messages/s at 5 kHz, which 100 pairs on two cores
    cannot carry (their reader queues overflowed: time gaps of seconds, STALE inputs),
    and each message costs the same CPU at both ends whatever its length.
    ``sample_rate_hz`` None: the simulator's default. The executables, node names and
    defaults are their plugins' (fleet_plugins).
    """
    sim, analysis, recorder = fleet_plugins()
    if sample_rate_hz is None:
        sample_rate_hz = sim.table['sample_rate_hz'].default
    per_gearbox = per_gearbox or {}
    steady_hops = int((extra_diag or {}).get('steady_hops',
                                             analysis.table['steady_hops'].default))
    bad = sorted(i for i in per_gearbox if not 1 <= i <= n_gearboxes)
    if bad:
        raise ScenarioError(f'no gearbox {bad[0]} in a fleet of {n_gearboxes}')
    nodes = []
    for i in range(1, n_gearboxes + 1):
        ns = f'gb{i}'
        nodes.append(_spec(sim, ns, {
            'sample_rate_hz': float(sample_rate_hz), 'seed': i,
            'block_size': max(1, int(round(FLEET_BLOCK_S * sample_rate_hz))),
            'real_time_factor': float(real_time_factor), 'publish_clock': False,
            **(extra_gearbox or {}), **per_gearbox.get(i, {})}))
        nodes.append(_spec(analysis, ns, {'hardware_id': f'gearbox_{i}',
                                          'hop_phase': fleet_hop_phase(i, steady_hops),
                                          **(extra_diag or {})}))
    if record:
        if recorder is None:
            raise ScenarioError('no recorder plugin installed: a fleet cannot record')
        nodes.append(_spec(recorder, '', {}))
    return Scenario(f'fleet_{n_gearboxes}', f'{n_gearboxes} gearbox + diagnostics pairs',
                    float(duration_s), float(real_time_factor), nodes,
                    record='all' if record else False)


def node_statuses(log) -> dict:
    """``{'<ns>/<node>': Status}``: each node's overall status from the last status of
    each of its tasks (cm_base.status.merge_by_node), values merged."""
    return merge_by_node((name, series[-1][1], series[-1][3], series[-1][2])
                         for name, series in sorted(log.estimates.items()) if series)


def fleet_machines(scenario, log):
    """One dict per pair of a fleet run, in namespace order: its diagnostics node's
    overall status (matched by the hardware_id of its modal tracking status, so it
    holds whatever the node is called) and its gearbox's last ground truth."""
    merged = node_statuses(log)
    last = {}   # hardware_id -> (status name, level, values, message)
    for name, series in log.estimates.items():
        if status_kind(name) != MODAL_TRACKING or not series:   # gearbox_sim: same hw
            continue
        st = merged[status_node(name)]
        last[series[-1][4]] = (name, st.level.name, st.values, st.message)
    rows = []
    analysis = fleet_plugins()[1].executable
    for spec in scenario.nodes:
        if spec.executable != analysis:
            continue
        ns = spec.namespace.strip('/')
        hw = spec.params.get('hardware_id', '')
        name, level, values, message = last.get(hw, ('', 'none', {}, 'no status seen'))
        truth = log.tables.get(TRUTH_TOPIC, {}).get(ns, [])
        rows.append({'namespace': ns, 'hardware_id': hw, 'status_name': name, 'level': level,
                     'message': message, 'values': values,
                     'true_hz': modes_of(truth[-1][1]) if truth else {},
                     'est_hz': modes_of(values)})
    return rows


def format_fleet(rows, wall_s):
    """The fleet table: one line per machine, then the count per level."""
    def num(v, spec):
        return format(v, spec) if isinstance(v, float) and v == v else '-'

    def modes(d):
        return ' '.join(f'{v:.1f}' for v in d.values()) or '-'

    lines = [f'fleet of {len(rows)} machine(s), {wall_s:.1f} s wall',
             f"{'ns':5s} {'hardware_id':12s} {'status name':34s} {'level':6s} {'rate Hz':>8s} "
             f"{'blocks':>7s}  true modes (Hz) | estimated (Hz) | message"]
    for r in rows:
        v = r['values']
        lines.append(f"{r['namespace']:5s} {r['hardware_id']:12s} {r['status_name'][:34]:34s} "
                     f"{r['level']:6s} {num(v.get('input_rate_hz'), '.0f'):>8s} "
                     f"{num(v.get('blocks_received'), '.0f'):>7s}  "
                     f"{modes(r['true_hz'])} | {modes(r['est_hz'])} | {r['message']}")
    levels = {}
    for r in rows:
        levels[r['level']] = levels.get(r['level'], 0) + 1
    lines.append('levels: ' + ', '.join(f'{n} {lvl}' for lvl, n in sorted(levels.items())))
    return '\n'.join(lines)


def param_assignments(items, what, per_index=False):
    """``[I:]KEY=VALUE`` strings -> ({key: value}, {i: {key: value}}); values read as YAML."""
    import yaml
    common, indexed = {}, {}
    for item in items or ():
        target = common
        text = item
        if per_index and ':' in item.split('=', 1)[0]:
            idx, text = item.split(':', 1)
            if not idx.isdigit():
                raise _cli_error(f'{what} {item!r}: the gearbox index before ":" must be a number')
            target = indexed.setdefault(int(idx), {})
        key, eq, value = text.partition('=')
        if not eq or not key:
            raise _cli_error(f'{what} {item!r}: expected KEY=VALUE')
        try:
            target[key] = yaml.safe_load(value)
        except yaml.YAMLError:
            raise _cli_error(f'{what} {item!r}: value is not valid YAML') from None
    return common, indexed


def _fleet(args):
    if args.gearboxes < 1:
        raise _cli_error('--gearboxes must be at least 1')
    if args.duration <= 0:
        raise _cli_error('--duration must be positive')
    if args.hosts < 0:
        raise _cli_error('--hosts must be 0 (one process per node) or more')
    gb_all, gb_one = param_assignments(args.gearbox_param, '--gearbox-param', per_index=True)
    diag_all, _ = param_assignments(args.diag_param, '--diag-param')
    try:
        sc = fleet_scenario(args.gearboxes, args.duration, args.sample_rate_hz,
                            args.real_time_factor, extra_gearbox=gb_all, extra_diag=diag_all,
                            record=args.record, per_gearbox=gb_one)
        print(f'running {sc.description} for {sc.duration_s:.0f} s', file=sys.stderr)
        log = run_scenario(sc, out_dir=args.output, record=args.record, hosts=args.hosts)
    except (ScenarioError, PluginError) as exc:   # PluginError: a pair's plugin missing
        raise _cli_error(exc) from None
    rows = fleet_machines(sc, log)
    print(format_fleet(rows, log.wall_s))
    if args.record and log.bag:
        print(f'recording: {log.bag}')
    if args.json:
        with open_output(args.json) as f:
            json.dump({'wall_s': log.wall_s, 'bag': log.bag, 'machines': rows}, f, indent=1,
                      default=str)
    return 0


def register(sub):
    p = sub.add_parser('run', help='run a scenario (whole graph, sim time) and summarise it',
                       description=__doc__.split('\n\n')[0])
    p.add_argument('scenario', nargs='?', help='library name (see --list) or path to a YAML file')
    p.add_argument('--list', action='store_true', help='list the scenario library')
    p.add_argument('--output', default='bags', help='folder for the run (default bags/)')
    p.add_argument('--duration', type=float, help='override duration_s (simulated seconds)')
    p.add_argument('--real-time-factor', type=float, help='override real_time_factor')
    p.add_argument('--no-record', action='store_true', help='do not record a bag')
    p.add_argument('--no-report', action='store_true', help='do not draw the report image')
    p.add_argument('--json', metavar='FILE', help='also write the summary as JSON')
    p.set_defaults(func=_run)

    p = sub.add_parser('report', help='draw the report image of a recording')
    p.add_argument('bag', help='.mcap file or bag folder')
    p.add_argument('--output', help='PNG path (default: beside the bag)')
    p.set_defaults(func=_report)

    p = sub.add_parser('fleet', help='run N namespaced gearbox + diagnostics pairs',
                       description='N gearbox + diagnostics pairs in namespaces gb1..gbN '
                                   '(hardware_id gearbox_<i>), real time; prints each status. '
                                   f'The gearboxes send {FLEET_BLOCK_S:g} s blocks (override: '
                                   '--gearbox-param block_size=N).')
    p.add_argument('--gearboxes', type=int, default=3, help='number of pairs (default 3)')
    p.add_argument('--duration', type=float, default=30.0, help='wall seconds to run (default 30)')
    p.add_argument('--sample-rate-hz', type=float,
                   help="gearbox sample rate, Hz (default: gearbox_sim's sample_rate_hz)")
    p.add_argument('--real-time-factor', type=float, default=1.0)
    p.add_argument('--gearbox-param', action='append', metavar='[I:]KEY=VALUE',
                   help='gearbox parameter for every gearbox, or gearbox I only '
                        '(e.g. 2:mesh_stiffness_factor=0.8); repeatable')
    p.add_argument('--diag-param', action='append', metavar='KEY=VALUE',
                   help='diagnostics parameter for every pair (e.g. window_s=4); repeatable')
    p.add_argument('--hosts', type=int, default=os.cpu_count() or 1,
                   help='node_host processes holding the pairs (default: one per CPU, '
                        f'{os.cpu_count()} here); 0 = one process per node')
    p.add_argument('--record', action='store_true', help='record every topic to bags/')
    p.add_argument('--output', default='bags')
    p.add_argument('--json', metavar='FILE', help='also write the machines as JSON')
    p.set_defaults(func=_fleet)
