"""Scenario files: what runs, with which parameters, and what happens when (no ROS import).

A scenario is a YAML file (the package's library lives in
``condition_monitoring_sim/scenarios/``)::

    name: uniform_crack
    description: words shown by `cm_sim run --list`
    duration_s: 60            # simulated seconds
    real_time_factor: 5.0     # of the time source (0 = as fast as possible)
    time_source: gearbox_sim  # node publishing /clock; every other node gets use_sim_time
    record: all               # all | false | [topic, ...]
    params_file: uniform_crack.yaml   # the nodes' parameters, ROS --params-file format
    nodes:
      - executable: gearbox_sim
        name: gearbox_sim     # optional, default = executable
        namespace: ''         # optional
        params: {noise_rel: 0.05}   # optional, over the params file's
        remap: {}             # optional, from: to

A params file (``config/<name>.yaml``, found in the repository's ``config/``, the
installed ``share/condition_monitoring_sim/config`` or beside the scenario file)
holds ``/<ns>/<node>: {ros__parameters: {...}}`` entries (and ``/**`` for every
node), so the same file starts a node by hand:
``ros2 run condition_monitoring_sim gearbox_sim --ros-args --params-file config/healthy.yaml``.
    events:
      - at_s: 30
        node: gearbox_sim     # name (with namespace: gb1/gearbox_sim)
        set: {mesh_stiffness_factor: 0.8}
        label: crack          # optional, shown in summaries and reports
"""
import os
from dataclasses import dataclass, field

import yaml

from cm_base.plugins import RECORDER, SIMULATOR, NodePlugin, load_plugins, plugin

SCENARIO_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'scenarios')


class ScenarioError(ValueError):
    """A scenario file is missing or malformed; the text says where."""


@dataclass
class NodeSpec:
    executable: str
    name: str
    namespace: str = ''
    params: dict = field(default_factory=dict)
    remap: dict = field(default_factory=dict)

    @property
    def path(self):
        """Node path as used by events and services: ``ns/name`` (no leading slash)."""
        return f'{self.namespace.strip("/")}/{self.name}'.lstrip('/')

    @property
    def plugin(self) -> NodePlugin:
        """The node plugin of its executable (cm_base.plugins)."""
        return plugin(self.executable)

    def has_role(self, role: str) -> bool:
        """Whether its plugin has this bring-up role (cm_base.plugins.ROLES)."""
        return self.plugin.role == role


@dataclass
class Event:
    at_s: float
    node: str
    set: dict
    label: str = ''


@dataclass
class Scenario:
    name: str
    description: str
    duration_s: float
    real_time_factor: float
    nodes: list
    events: list = field(default_factory=list)
    time_source: str = ''
    record: object = 'all'
    source: str = ''

    def node(self, path):
        for n in self.nodes:
            if n.path == path.lstrip('/'):
                return n
        raise ScenarioError(f'{self.name}: no node {path!r} (have {[n.path for n in self.nodes]})')

    def first_event(self, label=None):
        events = [e for e in self.events if label is None or e.label == label]
        return min(events, key=lambda e: e.at_s) if events else None

    def apply_overrides(self, duration_s=None, real_time_factor=None):
        """A command line's --duration / --real-time-factor, checked (ScenarioError).

        A shorter run drops the events at or after its end; the real-time factor is
        given to every simulator that sets its own, so all keep one pace.
        """
        if duration_s is not None:
            if not duration_s > 0:
                raise ScenarioError(f'--duration must be positive, got {duration_s:g}')
            self.duration_s = float(duration_s)
            self.events = [e for e in self.events if e.at_s < self.duration_s]
        if real_time_factor is not None:
            if not real_time_factor >= 0:
                raise ScenarioError(f'--real-time-factor must be >= 0, got {real_time_factor:g}')
            self.real_time_factor = float(real_time_factor)
            for n in self.nodes:
                if 'real_time_factor' in n.params:
                    n.params['real_time_factor'] = self.real_time_factor


def list_scenarios():
    """Names of the scenarios shipped with the package, sorted."""
    return sorted(f[:-5] for f in os.listdir(SCENARIO_DIR) if f.endswith('.yaml'))


def scenario_path(name_or_path):
    if os.path.exists(name_or_path):
        return name_or_path
    candidate = os.path.join(SCENARIO_DIR, name_or_path + '.yaml')
    if os.path.exists(candidate):
        return candidate
    raise ScenarioError(f'no scenario {name_or_path!r}: not a file, and not one of '
                        + ', '.join(list_scenarios()))


def load_scenario(name_or_path):
    """Read and validate a scenario by library name or file path."""
    path = scenario_path(name_or_path)
    try:
        with open(path) as f:
            raw = yaml.safe_load(f)
    except yaml.YAMLError as exc:
        raise ScenarioError(f'{path}: not valid YAML ({str(exc).splitlines()[0]})') from None
    return parse_scenario(raw, source=path)


def parse_scenario(raw, source='<dict>'):
    if not isinstance(raw, dict):
        raise ScenarioError(f'{source}: a scenario is a mapping of keys')
    unknown = set(raw) - {'name', 'description', 'duration_s', 'real_time_factor', 'time_source',
                          'record', 'nodes', 'events', 'params_file'}
    if unknown:
        raise ScenarioError(f'{source}: unknown key(s) {sorted(unknown)}')
    name = str(raw.get('name') or os.path.splitext(os.path.basename(source))[0])
    duration = _number(raw.get('duration_s'), f'{source}: duration_s', lo=0.1)
    rtf = _number(raw.get('real_time_factor', 1.0), f'{source}: real_time_factor', lo=0.0)
    from_file = {}
    if raw.get('params_file'):
        from_file = load_params_file(find_params_file(str(raw['params_file']), source))
    nodes = []
    for i, spec in enumerate(raw.get('nodes') or []):
        where = f'{source}: nodes[{i}]'
        if not isinstance(spec, dict) or 'executable' not in spec:
            raise ScenarioError(f'{where}: needs an executable')
        exe = spec['executable']
        if exe not in load_plugins():
            raise ScenarioError(f'{where}: unknown executable {exe!r} '
                                f'(one of {", ".join(load_plugins())})')
        params = spec.get('params') or {}
        remap = spec.get('remap') or {}
        if not isinstance(params, dict) or not isinstance(remap, dict):
            raise ScenarioError(f'{where}: params and remap are mappings')
        node = NodeSpec(exe, str(spec.get('name', exe)), str(spec.get('namespace', '')),
                        {}, {str(k): str(v) for k, v in remap.items()})
        node.params = {**from_file.get('/**', {}), **from_file.get('/' + node.path, {}),
                       **params}
        nodes.append(node)
    if not nodes:
        raise ScenarioError(f'{source}: no nodes')
    paths = [n.path for n in nodes]
    if len(set(paths)) != len(paths):
        raise ScenarioError(f'{source}: two nodes with the same name: {paths}')
    sc = Scenario(name, str(raw.get('description', '')).strip(), duration, rtf, nodes,
                  time_source=str(raw.get('time_source', '')), record=raw.get('record', 'all'),
                  source=source)
    if sc.time_source and not sc.node(sc.time_source).plugin.clock:
        raise ScenarioError(f'{source}: time_source {sc.time_source} cannot publish /clock '
                            f'(its executable has no publish_clock)')
    for i, ev in enumerate(raw.get('events') or []):
        where = f'{source}: events[{i}]'
        if not isinstance(ev, dict) or not isinstance(ev.get('set'), dict):
            raise ScenarioError(f'{where}: needs at_s, node and a set mapping')
        at = _number(ev.get('at_s'), f'{where}: at_s', lo=0.0)
        if at > duration:
            raise ScenarioError(f'{where}: at_s {at} is after the end ({duration} s)')
        sc.node(str(ev.get('node', '')))
        sc.events.append(Event(at, str(ev['node']).lstrip('/'), dict(ev['set']),
                               str(ev.get('label', ''))))
    sc.events.sort(key=lambda e: e.at_s)
    if not (sc.record in ('all', False, None) or isinstance(sc.record, list)):
        raise ScenarioError(f'{source}: record is all, false or a list of topics')
    return sc


def find_params_file(name, scenario_source=''):
    """Path of a scenario's params file: as given, in the repository's config/, in the
    installed share/condition_monitoring_sim/config, or beside the scenario file."""
    here = os.path.dirname(os.path.abspath(__file__))
    dirs = [os.path.join(os.path.dirname(here), 'config')]
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(os.path.join(get_package_share_directory('condition_monitoring_sim'),
                                 'config'))
    except Exception:   # not installed as a ROS package (the venv route)
        pass
    if scenario_source and os.path.exists(scenario_source):
        dirs.append(os.path.dirname(os.path.abspath(scenario_source)))
    for path in [name] + [os.path.join(d, name) for d in dirs]:
        if os.path.isfile(path) and not (scenario_source and os.path.exists(scenario_source)
                                         and os.path.samefile(path, scenario_source)):
            return path
    raise ScenarioError(f'params file {name!r} not found (looked in {", ".join(dirs)})')


def load_params_file(path):
    """A ROS 2 params file -> {'/ns/node' or '/**': {name: value}} (ScenarioError if malformed)."""
    try:
        with open(path) as f:
            raw = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ScenarioError(f'{path}: {str(exc).splitlines()[0]}') from None
    out = {}
    for key, body in raw.items() if isinstance(raw, dict) else ():
        params = body.get('ros__parameters') if isinstance(body, dict) else None
        if not isinstance(params, dict):
            raise ScenarioError(f'{path}: {key}: needs a ros__parameters mapping')
        out['/' + str(key).strip('/')] = params     # '/**' stays '/**'
    if not isinstance(raw, dict):
        raise ScenarioError(f'{path}: a params file is a mapping of node names')
    return out


def _number(v, where, lo=None):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f'{where} must be a number, got {v!r}')
    if lo is not None and v < lo:
        raise ScenarioError(f'{where} must be >= {lo}, got {v}')
    return float(v)


def node_parameters(scenario, spec, epoch_s=0.0, record_path=None, managed=False):
    """The parameters a scenario's node starts with: its own, plus the run's time base.

    Every simulator gets the run's ``epoch_s``; the time source publishes /clock at the
    scenario's real-time factor, every other node follows it (use_sim_time); a recorder
    writes to ``record_path``. ``managed``: brought up by lifecycle transitions
    (autostart false), the time source holding at the first event (or the end).
    The one place both ``cm_sim run`` and the launch file take them from.
    """
    params = spec.plugin.table.typed(spec.params)
    simulator = spec.has_role(SIMULATOR)
    if simulator:
        params['epoch_s'] = float(epoch_s)
    if scenario.time_source and spec.path == scenario.time_source:
        params.update(publish_clock=True, real_time_factor=scenario.real_time_factor)
        if managed and simulator:   # events land exactly: the stream
            # holds at each (graph.run_scenario)
            params['pause_at_s'] = (scenario.events[0].at_s if scenario.events
                                    else scenario.duration_s)
    elif scenario.time_source:
        params['use_sim_time'] = True
    if spec.has_role(RECORDER) and record_path:
        params['output'] = record_path
    if managed:
        params['autostart'] = False
    return params


def launch_plan(scenario, epoch_s=0.0):
    """What ``launch/scenario.launch.py`` starts for a scenario, as plain data.

    Returns ``(nodes, timed)``: ``nodes`` are dicts with package, executable,
    name, namespace, parameters and remappings in launch_ros' terms (the same
    parameters ``cm_sim run`` passes); ``timed`` are ``(wall_delay_s, node path,
    {param: value})``: launch timers run on wall time, so an event at sim time t
    fires after t / real_time_factor seconds (at real time when the factor is 0).
    """
    nodes = []
    for spec in scenario.nodes:
        params = node_parameters(scenario, spec, epoch_s)
        nodes.append({'package': 'condition_monitoring_sim', 'executable': spec.executable,
                      'name': spec.name, 'namespace': spec.namespace, 'parameters': params,
                      'remappings': list(spec.remap.items())})
    rtf = scenario.real_time_factor or 1.0
    timed = [(e.at_s / rtf, e.node, dict(e.set)) for e in scenario.events]
    return nodes, timed
