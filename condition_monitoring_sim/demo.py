"""``cm_sim demo``: the whole graph on sim time, the main job of the README.

Runs the library scenario ``demo`` (condition_monitoring_sim/scenarios/demo.yaml):
gearbox_sim (the /clock source, faster than real time), diagnostics following
it, compactor_sim with the smart controller near a wall, and the recorder.
The gearbox is healthy, then takes the paper's Table 2 crack (every mesh at
0.8 of its stiffness); the summary gives the true and estimated natural
frequencies before and after, the detection delay, the compaction reached,
the energy and the wall PPV; the recording and its report image go to bags/.
"""
from cm_base.errors import CliError
from condition_monitoring_sim.runner import print_summary, run_and_summarise
from condition_monitoring_sim.scenario import ScenarioError, load_scenario


def register(subparsers):
    p = subparsers.add_parser('demo', help='run the whole graph: gearbox crack + smart compactor',
                              description=__doc__.split('\n\n')[0])
    p.add_argument('--duration', type=float, help='simulated seconds (default: the scenario\'s, 80)')
    p.add_argument('--crack-at', type=float, help='sim time of the crack (default 40)')
    p.add_argument('--real-time-factor', type=float, help='sim seconds per wall second (default 4)')
    p.add_argument('--output', default='bags', help='folder for the recording (default bags/)')
    p.add_argument('--no-record', action='store_true', help='do not record (no report either)')
    p.add_argument('--json', metavar='FILE', help='also write the summary as JSON')
    p.set_defaults(func=run_demo)


def demo_scenario(duration_s=None, crack_at_s=None, real_time_factor=None):
    """The demo Scenario with the command line's overrides applied; ScenarioError if they clash."""
    sc = load_scenario('demo')
    crack = sc.first_event('crack')
    if crack_at_s is not None:
        crack.at_s = crack_at_s
    sc.apply_overrides(duration_s, real_time_factor)
    if crack not in sc.events or not crack.at_s > 0:   # dropped: at or after the end
        raise ScenarioError(f'--crack-at {crack.at_s:g} must lie inside the run (0, {sc.duration_s:g}) s')
    return sc


def run_demo(args):
    try:
        sc = demo_scenario(args.duration, args.crack_at, args.real_time_factor)
        summary = run_and_summarise(sc, out_dir=args.output, record=not args.no_record)
    except ScenarioError as exc:
        raise CliError(str(exc)) from None
    print_summary(summary, args.json)
    return 0
