"""The node plugin contract: how a node package tells the application what it runs.

A package describes each of its node executables once, as a ``NodePlugin`` in its
``plugin.py``, and names it in setup.py under the entry-point group ``ENTRY_POINT_GROUP``::

    'condition_monitoring_sim.nodes': ['gearbox_sim = gearbox_sim.plugin:PLUGIN']

The application (bring-up, node host, parameter tables, run summary, report) reads every plugin
with ``load_plugins()`` and holds no list of executables of its own. A plugin module
imports only light things (its parameter table, its summary functions); the node class is
named by import path and imported when a process hosts it, and so is its report section
(``ReportSection``: its panels of the report image) when a report is drawn. No ROS import
here.
"""
from __future__ import annotations

import functools
import importlib
import importlib.metadata
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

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
class ReportPanel:
    """One panel of the report image (condition_monitoring_sim.report).

    ``draw(figure, axes, series)`` draws it on the matplotlib ``axes`` from its section's
    ``series`` (``figure`` is there for colour bars) and returns whether the recording
    held its data (False: the report writes 'no data' on it). ``wide``: a row of the
    image's whole width (else half: two to a row, after which the wide ones follow);
    ``height``: its row's height relative to a half-width row's.
    """

    title: str
    draw: Callable[[Any, Any, Any], bool]
    wide: bool = False
    height: float = 1.0


class ReportCollector(Protocol):
    """What a ReportSection's ``collector()`` makes for one recording."""

    def add(self, topic: str, namespace: str, t_s: float, msg: Any) -> None:
        """Take one message of a section's topic (log-time order)."""

    def series(self) -> Any:
        """What the section's panels draw, once every message is in."""


@dataclass(frozen=True)
class ReportSection:
    """A plugin's part of the report image: what it reads from a recording, its panels.

    ``topics``: the names it reads, relative ('gearbox/frf': in every namespace) or
    absolute ('/diagnostics'). The report reads the bag once and hands a fresh
    ``collector()`` each message of these topics as ``add(topic, namespace, t_s, msg)``:
    ``topic`` as listed here, ``namespace`` the recorded name's prefix ('/', '/gb1/'),
    ``t_s`` seconds since the recording's start; a malformed message may raise
    ValueError (it is skipped). ``series()`` then goes to every panel's ``draw``.
    """

    topics: tuple[str, ...]
    collector: Callable[[], ReportCollector]
    panels: tuple[ReportPanel, ...]

    def __post_init__(self) -> None:
        if not self.topics or not self.panels:
            raise PluginError('a report section needs topics and panels')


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
    report
        ``'module:NAME'`` of its ReportSection (its panels of the report image), imported
        only when a report is drawn; '' = none.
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
    report: str = ''

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise PluginError(f'{self.executable}: role {self.role!r} is not one of '
                              f'{", ".join(ROLES)}')
        if self.table.node != self.executable:
            raise PluginError(f'{self.executable}: its parameter table is for '
                              f'{self.table.node!r}')
        for what, path in (('node_class', self.node_class), ('report', self.report or ':')):
            if ':' not in path:
                raise PluginError(f"{self.executable}: {what} {path!r} is not 'module:NAME'")
        if bool(self.summary_key) != (self.summary_rows is not None) or \
                (self.summary_lines is not None and self.summary_rows is None):
            raise PluginError(f'{self.executable}: summary_key and summary_rows go together '
                              '(and summary_lines needs them)')

    def load_node_class(self) -> type:
        """The node class (PluginError naming the plugin when it cannot be imported)."""
        cls = self._import(self.node_class, 'node class')
        if not isinstance(cls, type):
            raise PluginError(f'{self.executable}: {self.node_class} is not a class')
        return cls

    def load_report(self) -> ReportSection | None:
        """Its ReportSection, None without one (PluginError naming the plugin when it
        cannot be imported or is something else)."""
        if not self.report:
            return None
        section = self._import(self.report, 'report')
        if not isinstance(section, ReportSection):
            raise PluginError(f'{self.executable}: report {self.report} is a '
                              f'{type(section).__name__}, not a ReportSection')
        return section

    def _import(self, path: str, what: str) -> Any:
        """The object a 'module:NAME' path names (PluginError naming the plugin)."""
        module, name = path.split(':', 1)
        try:
            return getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError, PluginError) as exc:
            raise PluginError(f'{self.executable}: {what} {path}: {exc}') from None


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
