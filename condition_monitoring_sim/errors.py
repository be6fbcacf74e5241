"""The command line's user error, in a module of its own: ``python -m
condition_monitoring_sim.cli`` runs cli.py as ``__main__``, and a class defined there
would be a second CliError that the sub-commands' ``raise`` does not match."""


class CliError(Exception):
    """Raised by a sub-command for a user error; printed as one line, exit code 2."""
