"""The command line's user error, in a module of its own.

``python -m condition_monitoring_sim.cli`` runs cli.py as ``__main__``, and a class
defined there would be a second CliError that the sub-commands' ``raise`` does not match.
"""


class CliError(Exception):
    """Raised by a sub-command for a user error; printed as one line, exit code 2."""


class MissingDependency(Exception):
    """An optional dependency (no rosdep key, a setup.py extra) is absent.

    The message is one line naming what is needed and the pip command. The CLI prints
    it like a CliError.
    """
