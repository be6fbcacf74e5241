"""The node plugin contract: how a node package tells the application what it runs.

A package describes each of its node executables once, as a ``NodePlugin`` in its
``plugin.py``, and names it in setup.py under the entry-point group ``ENTRY_POINT_GROUP``::

    'condition_monitoring_sim.nodes': ['gearbox_sim = gearbox_sim.plugin:PLUGIN']

The application (bring-up, node host, parameter tables, run summary) reads every plugin
with ``load_plugins()`` and holds no list of executables of its own. A plugin module
imports only light things (its parameter table, its summary functions); the node class is
named by import path and imported when a process hosts it. No ROS import here.
"""
from __future__ import annotations

import functools
import importlib
import importlib.metadata
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from cm_base.params import ParameterTable

ENTRY_POINT_GROUP = 'condition_monitoring_sim.nodes'

# roles in the bring-up (condition_monitoring_sim.graph.bring_up):
# a simulator makes the stream: it takes the run's epoch_s, is activated after every other
# node, and as the time source holds its stream at each event (pause_at_s);
# a consumer (analysis, replay) is activated before the simulators so it misses nothing;
# a recorder is a consumer that takes the bag path (``output``), is left out of a run
# without recording and is stopped last, so it writes the tail.
SIMULATOR, CONSUMER, RECORDER = 'simulator', 'consumer', 'recorder'
ROLES = (SIMULATOR, CONSUMER, RECORDER)

SummaryRows = Callable[[Any, Any], list[dict[str, Any]]]
SummaryLines = Callable[[list[dict[str, Any]]], list[str]]


class PluginError(ValueError):
    """A plugin that cannot be used; the text names the entry point and why."""


@dataclass(frozen=True)
class Topic:
    """A topic a node publishes, as the runner needs to know it.

    ``name`` is relative to the node's namespace. ``latched``: its publisher is
    transient-local, reliable, depth 1 (the runner subscribes to match). ``table``: a
    Float64MultiArray of labelled scalars the runner keeps for the summary
    (``RunLog.tables[name][namespace]``). ``awaited``: the simulators are not activated
    until it has its subscribers (the recorders, the nodes of its namespace that watch
    it, and the runner when it is a table).
    """

    name: str
    latched: bool = False
    table: bool = False
    awaited: bool = False


@dataclass(frozen=True)
class NodePlugin:
    """One node executable of a package.

    Parameters
    ----------
    executable
        The console script that starts the node (setup.py ``console_scripts``).
    node_class
        ``'module:Class'`` of the node; imported only by a process that holds it.
    table
        The node's parameter table (descriptors, ``--help``, README, launch defaults).
    role
        One of ``ROLES`` (see above): its place in the bring-up.
    offers
        Topics it publishes that the runner reads or waits for.
    watches
        Topics (relative names) it subscribes to: an ``awaited`` topic of its namespace
        waits for it.
    hostable
        Whether ``node_host`` may hold it: its class takes rclpy Node keyword arguments
        and ``resources`` (cm_base.node_utils.NodeResources).
    clock
        Whether it can be a scenario's time source (it has ``publish_clock`` and
        ``real_time_factor``).
    order
        Place in listings (parameter tables, summary, ``cm_sim --help``): lowest first.
    commands
        Modules that add ``cm_sim`` sub-commands (each has ``register(subparsers)``).
    summary_key, summary_rows, summary_lines
        The run summary's section of this plugin: ``summary_rows(scenario, log)`` makes
        the rows (plain dicts, kept under ``summary_key``), ``summary_lines(rows)`` the
        text lines ``cm_sim run`` prints. ``log`` is the runner's RunLog: ``events``,
        ``estimates`` (status name -> [(t_s, level, values, message, hardware_id)]),
        ``tables`` (topic -> namespace -> [(t_s, {label: value})]), ``sim_time_s``,
        ``epoch_s``.
    """

    executable: str
    node_class: str
    table: ParameterTable
    role: str
    offers: tuple[Topic, ...] = ()
    watches: tuple[str, ...] = ()
    hostable: bool = False
    clock: bool = False
    order: int = 100
    commands: tuple[str, ...] = ()
    summary_key: str = ''
    summary_rows: SummaryRows | None = None
    summary_lines: SummaryLines | None = None

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise PluginError(f'{self.executable}: role {self.role!r} is not one of '
                              f'{", ".join(ROLES)}')
        if self.table.node != self.executable:
            raise PluginError(f'{self.executable}: its parameter table is for '
                              f'{self.table.node!r}')
        if ':' not in self.node_class:
            raise PluginError(f"{self.executable}: node_class {self.node_class!r} is not "
                              "'module:Class'")
        if bool(self.summary_key) != (self.summary_rows is not None) or \
                (self.summary_lines is not None and self.summary_rows is None):
            raise PluginError(f'{self.executable}: summary_key and summary_rows go together '
                              '(and summary_lines needs them)')

    def load_node_class(self) -> type:
        """The node class (PluginError naming the plugin when it cannot be imported)."""
        module, name = self.node_class.split(':', 1)
        try:
            cls = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as exc:
            raise PluginError(f'{self.executable}: node class {self.node_class}: {exc}') from None
        if not isinstance(cls, type):
            raise PluginError(f'{self.executable}: {self.node_class} is not a class')
        return cls


def _load(entry: importlib.metadata.EntryPoint) -> NodePlugin:
    """The plugin an entry point names (PluginError saying which and why)."""
    where = f'entry point {entry.name!r} ({entry.value}) of {ENTRY_POINT_GROUP}'
    try:
        plugin = entry.load()
    except PluginError as exc:
        raise PluginError(f'{where}: {exc}') from None
    except Exception as exc:   # a plugin's own import error: named, not a traceback
        raise PluginError(f'{where}: cannot be loaded: {type(exc).__name__}: {exc}') from None
    if not isinstance(plugin, NodePlugin):
        raise PluginError(f'{where}: is a {type(plugin).__name__}, not a NodePlugin')
    if plugin.executable != entry.name:
        raise PluginError(f'{where}: declares executable {plugin.executable!r}')
    return plugin


@functools.cache
def load_plugins() -> Mapping[str, NodePlugin]:
    """Every installed node plugin, executable -> plugin, in ``order`` (then by name).

    Read once per process (``load_plugins.cache_clear()`` reads again). PluginError for a
    plugin that is broken or that declares an executable twice.
    """
    found: dict[str, NodePlugin] = {}
    for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        plugin = _load(entry)
        if plugin.executable in found and found[plugin.executable] != plugin:
            raise PluginError(f'executable {plugin.executable!r} is declared by two plugins')
        found[plugin.executable] = plugin
    return dict(sorted(found.items(), key=lambda kv: (kv[1].order, kv[0])))


def plugin(executable: str) -> NodePlugin:
    """The plugin of one executable (PluginError listing the known ones)."""
    plugins = load_plugins()
    if executable not in plugins:
        raise PluginError(f'unknown executable {executable!r} (one of {", ".join(plugins)})')
    return plugins[executable]


def dash(value: float | None, spec: str = '.2f') -> str:
    """A summary cell: the value formatted by ``spec``, or '-' when there is none."""
    return '-' if value is None else format(value, spec)
