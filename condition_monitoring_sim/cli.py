"""``cm_sim``: the package's command line (scenarios, model queries, offline analysis, bags).

Each area adds its own sub-commands from its own module; this file only
dispatches. A module of the application's (COMMAND_MODULES) or of a node plugin's
(NodePlugin.commands, cm_base.plugins) provides ``register(subparsers)``, which adds
parsers whose ``func(args)`` returns an exit code.
"""
import argparse
import importlib
import sys

from cm_base.errors import CliError, MissingDependency
from cm_base.paths import PathError
from cm_base.plugins import PluginError, load_plugins
from condition_monitoring_sim import __version__

# the application's area modules -> register their sub-commands (the plugins' go between)
COMMAND_MODULES = [
    'condition_monitoring_sim.demo',      # demo
    'condition_monitoring_sim.runner',     # run, report, fleet
    'condition_monitoring_sim.tables',     # params
]


def command_modules() -> list[str]:
    """Every module that adds sub-commands: demo, the plugins' (in plugin order), then
    the application's run and params."""
    plugin_modules = [m for p in load_plugins().values() for m in p.commands]
    return list(dict.fromkeys(COMMAND_MODULES[:1] + plugin_modules + COMMAND_MODULES[1:]))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='cm_sim',
        description='Condition-monitoring simulator: planetary gearbox and soil compactor with '
                    'known faults, modal diagnostics, MCAP recording.')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for name in command_modules():
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and name.startswith(exc.name):
                continue  # that area is not part of this build
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
    except PluginError as exc:       # a broken plugin: named, one line
        print(f'cm_sim: error: {exc}', file=sys.stderr)
        return 2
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
