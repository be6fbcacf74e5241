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

from condition_monitoring_sim.scenario import (NodeSpec, Scenario, ScenarioError, list_scenarios,
                                               load_scenario)


def _cli_error(exc):
    from condition_monitoring_sim.cli import CliError
    return CliError(str(exc))


def progress_printer(duration_s, stream=None):
    """A progress callback printing one status line (rewritten in place on a terminal)."""
    stream = stream or sys.stderr
    tty = stream.isatty()

    def show(t, wall, watcher):
        parts = [f'sim {t:6.1f}/{duration_s:.0f} s', f'wall {wall:5.1f} s']
        with watcher.lock:
            for name, series in sorted(watcher.log.estimates.items()):
                if series:
                    parts.append(f'{name.split(":")[0]} {series[-1][1]}')
            for ns, series in sorted(watcher.log.compactor.items()):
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
    from condition_monitoring_sim.graph import run_scenario
    from condition_monitoring_sim.summary import format_summary, summarise
    show = None if quiet else progress_printer(scenario.duration_s)
    if not quiet:
        print(f'running scenario {scenario.name}: {scenario.description}', file=sys.stderr)
    log = run_scenario(scenario, out_dir=out_dir, record=record, progress=show,
                       wall_limit_s=wall_limit_s)
    if show:
        show.finish()
    summary = summarise(scenario, log)
    if record and report and log.bag and os.path.exists(log.bag):
        from condition_monitoring_sim.report import make_report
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
    try:
        sc = load_scenario(args.scenario)
        if args.duration is not None:
            sc.duration_s = args.duration
            sc.events = [e for e in sc.events if e.at_s <= args.duration]
        if args.real_time_factor is not None:
            sc.real_time_factor = args.real_time_factor
        summary = run_and_summarise(sc, out_dir=args.output, record=not args.no_record,
                                    report=not args.no_report)
    except ScenarioError as exc:
        raise _cli_error(exc) from None
    print(summary['text'])
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({k: v for k, v in summary.items() if k != 'text'}, f, indent=1, default=str)
    return 0


def _report(args):
    from condition_monitoring_sim.report import make_report
    from recording.bag import BagError
    out = args.output or os.path.splitext(args.bag.rstrip('/'))[0] + '_report.png'
    if not os.path.exists(args.bag):
        raise _cli_error(f'{args.bag}: no such file or folder')
    try:
        path = make_report(args.bag, out)
    except (OSError, ValueError, BagError) as exc:
        raise _cli_error(exc) from None
    print(path)
    return 0


def fleet_scenario(n_gearboxes, duration_s, sample_rate_hz=5000.0, real_time_factor=1.0,
                   extra_gearbox=None, extra_diag=None, record=False):
    """N namespaced gearbox + diagnostics pairs (gb1 ... gbN), each its own hardware_id."""
    nodes = []
    for i in range(1, n_gearboxes + 1):
        ns = f'gb{i}'
        nodes.append(NodeSpec('gearbox_sim', 'gearbox_sim', ns,
                              {'sample_rate_hz': float(sample_rate_hz), 'seed': i,
                               'real_time_factor': float(real_time_factor),
                               'publish_clock': False, **(extra_gearbox or {})}))
        nodes.append(NodeSpec('diagnostics', 'diagnostics', ns,
                              {'hardware_id': f'gearbox_{i}', **(extra_diag or {})}))
    if record:
        nodes.append(NodeSpec('recorder', 'recorder', '', {}))
    return Scenario(f'fleet_{n_gearboxes}', f'{n_gearboxes} gearbox + diagnostics pairs',
                    float(duration_s), float(real_time_factor), nodes, record='all' if record else False)


def _fleet(args):
    if args.gearboxes < 1:
        raise _cli_error('--gearboxes must be at least 1')
    sc = fleet_scenario(args.gearboxes, args.duration, args.sample_rate_hz, record=args.record)
    try:
        summary = run_and_summarise(sc, out_dir=args.output, record=args.record, report=False)
    except ScenarioError as exc:
        raise _cli_error(exc) from None
    print(summary['text'])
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

    p = sub.add_parser('fleet', help='run N namespaced gearbox + diagnostics pairs')
    p.add_argument('--gearboxes', type=int, default=3, help='number of pairs (default 3)')
    p.add_argument('--duration', type=float, default=30.0, help='seconds to run (default 30)')
    p.add_argument('--sample-rate-hz', type=float, default=5000.0)
    p.add_argument('--record', action='store_true', help='record every topic to bags/')
    p.add_argument('--output', default='bags')
    p.set_defaults(func=_fleet)
