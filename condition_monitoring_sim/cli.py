"""``cm_sim``: the package's command line (scenarios, model queries, offline analysis, bags).

Each area adds its own sub-commands from its own module; this file only
dispatches. A module in COMMAND_MODULES provides ``register(subparsers)``,
which adds parsers whose ``func(args)`` returns an exit code.
"""
import argparse
import importlib
import sys

from cm_base.errors import CliError, MissingDependency
from cm_base.paths import PathError
from condition_monitoring_sim import __version__

# area module -> registers its sub-commands
COMMAND_MODULES = [
    'condition_monitoring_sim.demo',      # demo
    'gearbox_sim.cli',                    # modes
    'diagnostics.cli',                    # analyze
    'diagnostics.fleet_cli',              # fleet-analyze
    'recording.cli',                      # bag info / export
    'compactor_sim.cli',                  # compactor
    'condition_monitoring_sim.runner',     # run, report, fleet
    'condition_monitoring_sim.tables',     # params
]


def build_parser():
    parser = argparse.ArgumentParser(
        prog='cm_sim',
        description='Condition-monitoring simulator: planetary gearbox and soil compactor with '
                    'known faults, modal diagnostics, MCAP recording.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and name.startswith(exc.name):
                continue  # that area is not part of this build
            raise
        module.register(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    # PathError: e.g. an output that is an input; MissingDependency: an optional extra
    except (CliError, MissingDependency, PathError) as exc:
        print(f'cm_sim {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'cm_sim {args.command}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
