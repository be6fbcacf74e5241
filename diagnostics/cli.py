"""``cm_sim`` sub-commands of the diagnostics area.

``analyze`` (offline modal tracking of a recording) needs the recording reader
of the recording area; until it is merged this module registers nothing.
"""


def register(subparsers):
    """Add the diagnostics sub-commands to ``cm_sim`` (none yet; see the module docstring)."""
    return subparsers
