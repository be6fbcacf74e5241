"""Nodes register themselves (cm_base.plugins): a toy node in a distribution of its own,
installed the way pip installs one (a .dist-info with entry_points.txt on the path, its
console script on PATH), is found by every part of the application with no file of the
package touched: the parameter tables and ``cm_sim params``, its own ``cm_sim`` sub-command,
scenario files, the bring-up of ``cm_sim run`` (a process of its own, and in a node_host),
the run summary and the report image."""
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from conftest import executable

from cm_base.plugins import (CONSUMER, NodePlugin, PluginError, ReportSection, Topic,
                             load_plugins)

TOY_MODULE = '''
"""A toy node: publishes toy/count, a labelled table of its tick count, at rate_hz."""
from std_msgs.msg import Float64MultiArray

from cm_base.messages import msg_to_scalars, scalars_to_msg
from cm_base.node_utils import ManagedNode, NodeParameters, run_node
from cm_base.params import AUTOSTART, Param, ParameterTable
from cm_base.plugins import CONSUMER, NodePlugin, ReportPanel, ReportSection, Topic

TABLE = ParameterTable('toy_node', [
    AUTOSTART,
    Param('rate_hz', 10.0, 'ticks per second (wall clock)', 'Hz', (0.1, 100.0)),
], summary='A toy node of a plugin test.')


class ToyNode(ManagedNode):
    def __init__(self, **node_kwargs):
        super().__init__('toy_node', **node_kwargs)
        self.params = NodeParameters(self, TABLE, configured=self.is_configured)
        self.ticks = 0

    def configure_node(self, values):
        self.pub = self.own(self.create_lifecycle_publisher(Float64MultiArray, 'toy/count',
                                                            10))
        self.own(self.create_timer(1.0 / values['rate_hz'], self._tick))

    def _tick(self):
        if self.active:
            self.ticks += 1
            self.pub.publish(scalars_to_msg({'ticks': self.ticks}))


def rows(scenario, log):
    return [{'namespace': ns, 'tables_seen': len(series),
             'last_ticks': series[-1][1]['ticks'] if series else None}
            for ns, series in sorted(log.tables.get('toy/count', {}).items())]


def lines(rows):
    return [f"toy {r['namespace'] or '/'}: {r['tables_seen']} tables seen" for r in rows]


def main(argv=None):
    return run_node(ToyNode, 'toy_node', 'A toy node.', argv)


def register(sub):
    sub.add_parser('toy', help='a sub-command of the toy plugin').set_defaults(
        func=lambda args: print('the toy plugin answers') or 0)


class ToySeries:
    """The report's collector: the ticks of every namespace, in time order."""
    def __init__(self):
        self.ticks = []

    def add(self, topic, namespace, t_s, msg):
        self.ticks.append((t_s, msg_to_scalars(msg)['ticks']))

    def series(self):
        return self.ticks


def draw_ticks(fig, ax, ticks):
    if not ticks:
        return False
    ax.plot([t for t, _ in ticks], [n for _, n in ticks], 'o-')
    return True


REPORT = ReportSection(('toy/count',), ToySeries, (ReportPanel('toy ticks', draw_ticks),))

PLUGIN = NodePlugin('toy_node', 'cm_toy_node:ToyNode', TABLE, CONSUMER,
                    offers=(Topic('toy/count', table=True),), hostable=True,
                    commands=('cm_toy_node',),
                    summary_key='toys', summary_rows=rows, summary_lines=lines,
                    report='cm_toy_node:REPORT')
'''

TOY_SCENARIO = '''
name: toy
description: the toy node alone, on wall time
duration_s: 4
record: false
nodes:
  - executable: toy_node
    namespace: toys
'''


def _install(root, name, module_text, entry_points):
    """A distribution as pip leaves it: the module, its .dist-info, its console scripts."""
    (root / f'{name}.py').write_text(textwrap.dedent(module_text))
    info = root / f'{name}-0.1.dist-info'
    info.mkdir()
    (info / 'METADATA').write_text(f'Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n')
    (info / 'entry_points.txt').write_text(entry_points)
    bin_dir = root / 'bin'
    bin_dir.mkdir(exist_ok=True)
    for line in entry_points.split('[condition_monitoring_sim.nodes]')[0].splitlines():
        if '=' in line:
            script, target = (x.strip() for x in line.split('='))
            module, func = target.split(':')
            path = bin_dir / script
            path.write_text(f'#!{sys.executable}\nimport sys\nfrom {module} import {func}\n'
                            f'sys.exit({func}())\n')
            path.chmod(0o755)


@pytest.fixture
def toy(tmp_path, monkeypatch):
    """The toy distribution on sys.path and PYTHONPATH, its script on PATH."""
    root = tmp_path / 'site'
    root.mkdir()
    _install(root, 'cm_toy_node', TOY_MODULE,
             '[console_scripts]\ntoy_node = cm_toy_node:main\n\n'
             '[condition_monitoring_sim.nodes]\ntoy_node = cm_toy_node:PLUGIN\n')
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setenv('PYTHONPATH', os.pathsep.join(
        [str(root)] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    monkeypatch.setenv('PATH', f'{root / "bin"}{os.pathsep}{os.environ["PATH"]}')
    load_plugins.cache_clear()
    yield root
    load_plugins.cache_clear()


def test_the_package_registers_its_own_nodes():
    """Every plugin setup.py declares is found, in order, and each is a console script
    (a node package added is its folder and setup.py's lines: no list here to extend)."""
    import importlib.metadata
    from cm_base.plugins import ENTRY_POINT_GROUP
    dist = importlib.metadata.distribution('condition_monitoring_sim')
    declared = {e.name for e in dist.entry_points if e.group == ENTRY_POINT_GROUP}
    scripts = {e.name for e in dist.entry_points if e.group == 'console_scripts'}
    plugins = load_plugins()
    assert set(plugins) == declared and declared <= scripts
    assert [p.order for p in plugins.values()] == sorted(p.order for p in plugins.values())
    assert [e for e in plugins if e in BUILT_IN] == BUILT_IN
    assert {'gearbox_sim', 'diagnostics'} <= {e for e, p in plugins.items() if p.hostable}
    assert {'gearbox_sim', 'compactor_sim'} <= \
        {e for e, p in plugins.items() if p.role == 'simulator'}
    for p in plugins.values():
        assert p.load_node_class().__name__ == p.node_class.split(':')[1]
    assert {e for e, p in plugins.items() if p.load_report() is not None} == \
        {'diagnostics', 'compactor_sim'}


BUILT_IN = ['gearbox_sim', 'diagnostics', 'compactor_sim', 'recorder', 'player']


def test_a_toy_plugin_is_in_the_tables_params_scenarios_and_summary(toy, tmp_path):
    from condition_monitoring_sim.graph import RunLog
    from condition_monitoring_sim.scenario import load_scenario, node_parameters
    from condition_monitoring_sim.summary import format_summary, summarise
    from condition_monitoring_sim.tables import executables, readme_section
    assert executables()[-1] == 'toy_node'
    assert '#### `toy_node`' in readme_section() and '`rate_hz`' in readme_section()
    r = subprocess.run([executable('cm_sim'), 'params', 'toy_node'], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'Parameters of toy_node' in r.stdout and 'ticks per second' in r.stdout, r.stdout
    r = subprocess.run([executable('cm_sim'), 'toy'], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and r.stdout == 'the toy plugin answers\n', r.stdout + r.stderr
    path = tmp_path / 'toy.yaml'
    path.write_text(TOY_SCENARIO)
    sc = load_scenario(str(path))
    (spec,) = sc.nodes
    assert node_parameters(sc, spec, managed=True) == {'autostart': False}
    log = RunLog(sim_time_s=4.0, wall_s=4.0)
    log.tables['toy/count'] = {'toys': [(1.0, {'ticks': 1.0}), (2.0, {'ticks': 2.0})]}
    s = summarise(sc, log)
    assert s['toys'] == [{'namespace': 'toys', 'tables_seen': 2, 'last_ticks': 2.0}]
    assert s['machines'] == [] and s['compactors'] == []
    assert 'toy toys: 2 tables seen' in format_summary(s).splitlines()


def test_cm_sim_run_brings_up_a_toy_node_and_summarises_it(toy, tmp_path):
    path = tmp_path / 'toy.yaml'
    path.write_text(TOY_SCENARIO)
    out = tmp_path / 's.json'
    r = subprocess.run([executable('cm_sim'), 'run', str(path), '--output', str(tmp_path),
                        '--no-report', '--json', str(out)], capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 0, r.stdout + r.stderr
    (row,) = json.loads(out.read_text())['toys']
    # 10 ticks/s for about 4 s of run after activation: well above 5 on any machine
    assert row['namespace'] == 'toys' and row['tables_seen'] >= 5, row
    assert f"toy toys: {row['tables_seen']} tables seen" in r.stdout


def test_a_hosted_toy_node_comes_up_in_a_node_host(toy, tmp_path):
    from condition_monitoring_sim.graph import run_scenario
    from condition_monitoring_sim.scenario import load_scenario
    from condition_monitoring_sim.summary import summarise
    path = tmp_path / 'toy.yaml'
    path.write_text(TOY_SCENARIO)
    sc = load_scenario(str(path))
    log = run_scenario(sc, out_dir=str(tmp_path), record=False, hosts=1)
    (run_dir,) = [d for d in tmp_path.iterdir() if d.name.startswith('toy_')]
    assert 'member /toys/toy_node: up' in (run_dir / 'logs' / 'node_host_1.log').read_text()
    (row,) = summarise(sc, log)['toys']
    assert row['tables_seen'] >= 5, row


def test_a_toy_plugin_draws_its_panel_in_the_report(toy, tmp_path):
    """A real bag with the toy's table at 1 s intervals: the report lays the toy's panel
    out after the packages' half-width panels, before the wide strip, and draws the
    ticks as recorded; the packages' panels say they have no data."""
    import matplotlib.pyplot as plt

    from cm_base.messages import scalars_to_msg
    from condition_monitoring_sim.report import draw_report, make_report
    from recording.writer import BagWriter
    bag = BagWriter(str(tmp_path / 'toy.mcap'))
    for k in range(1, 6):
        bag.write_message('/toys/toy/count', scalars_to_msg({'ticks': float(k)}),
                          log_time_ns=int(1e9 * (100.0 + k)))
    bag.close()
    fig = draw_report(bag.path)
    titled = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in titled] == [
        'tracked modal frequencies', 'estimated FRF, input torque to angular vibration',
        'soil density at the end', 'compaction over time (grey: passes)', 'toy ticks',
        'channel health (sensor health of the diagnostics node)']
    toy_ax = titled[4]
    (line,) = toy_ax.lines
    assert list(line.get_ydata()) == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert np.allclose(line.get_xdata(), [0.0, 1.0, 2.0, 3.0, 4.0])   # s since the bag's start
    assert not toy_ax.texts and all(
        [t.get_text() for t in ax.texts] == ['no data in this recording']
        for ax in titled if ax is not toy_ax)
    # the toy's half-width panel opens a third row; the strip is the fourth, whole width
    assert toy_ax.get_position().width < 0.6 < titled[5].get_position().width
    assert titled[5].get_position().y1 < toy_ax.get_position().y0 < titled[2].get_position().y0
    plt.close(fig)
    png = make_report(bag.path, str(tmp_path / 'toy_report.png'))
    assert os.path.getsize(png) > 20_000


def test_a_broken_plugin_is_named_in_one_line(tmp_path, monkeypatch):
    root = tmp_path / 'site'
    root.mkdir()
    _install(root, 'cm_broken_node', 'raise ImportError("needs a library not installed")\n',
             '[condition_monitoring_sim.nodes]\nbroken_node = cm_broken_node:PLUGIN\n')
    monkeypatch.syspath_prepend(str(root))
    load_plugins.cache_clear()
    try:
        with pytest.raises(PluginError, match="entry point 'broken_node'.*needs a library"):
            load_plugins()
    finally:
        load_plugins.cache_clear()
    env = dict(os.environ, PYTHONPATH=str(root))
    r = subprocess.run([executable('cm_sim'), 'params'], capture_output=True, text=True,
                       timeout=60, env=env)
    assert r.returncode == 2 and r.stdout == '', r.stdout
    assert r.stderr.count('\n') == 1 and "'broken_node'" in r.stderr, r.stderr


def test_a_plugin_that_contradicts_itself_is_refused():
    from gearbox_sim.node_params import TABLE
    with pytest.raises(PluginError, match='role'):
        NodePlugin('gearbox_sim', 'gearbox_sim.node:GearboxSimNode', TABLE, 'time lord')
    with pytest.raises(PluginError, match="table is for 'gearbox_sim'"):
        NodePlugin('other', 'x:Y', TABLE, CONSUMER)
    with pytest.raises(PluginError, match='summary_key and summary_rows'):
        NodePlugin('gearbox_sim', 'gearbox_sim.node:GearboxSimNode', TABLE, CONSUMER,
                   offers=(Topic('t'),), summary_key='rows')
    with pytest.raises(PluginError, match='summary_lines needs them'):
        NodePlugin('gearbox_sim', 'gearbox_sim.node:GearboxSimNode', TABLE, CONSUMER,
                   summary_lines=lambda rows: [])
    with pytest.raises(PluginError, match="report 'REPORT' is not 'module:NAME'"):
        NodePlugin('gearbox_sim', 'gearbox_sim.node:GearboxSimNode', TABLE, CONSUMER,
                   report='REPORT')
    wrong = NodePlugin('gearbox_sim', 'gearbox_sim.node:GearboxSimNode', TABLE, CONSUMER,
                       report='gearbox_sim.plugin:PLUGIN')
    with pytest.raises(PluginError, match='gearbox_sim: report .* not a ReportSection'):
        wrong.load_report()
    with pytest.raises(PluginError, match='needs topics and panels'):
        ReportSection(('toy/count',), list, ())


def test_the_fleet_and_the_gearbox_launch_file_take_their_nodes_from_the_plugins():
    """cm_sim fleet's pairs and recorder, and launch/gearbox_sim.launch.py's node, are the
    plugins' executables, node names and parameter defaults."""
    import ast

    from cm_base.plugins import plugin
    from condition_monitoring_sim.runner import fleet_plugins, fleet_scenario
    sim, analysis, recorder = fleet_plugins()
    assert (sim, analysis, recorder) == (plugin('gearbox_sim'), plugin('diagnostics'),
                                         plugin('recorder'))
    sc = fleet_scenario(2, 5.0, record=True)
    assert [(n.executable, n.name, n.namespace) for n in sc.nodes] == [
        ('gearbox_sim', 'gearbox_sim', 'gb1'), ('diagnostics', 'diagnostics', 'gb1'),
        ('gearbox_sim', 'gearbox_sim', 'gb2'), ('diagnostics', 'diagnostics', 'gb2'),
        ('recorder', 'recorder', '')]
    assert sc.nodes[0].params['sample_rate_hz'] == sim.table['sample_rate_hz'].default
    # the launch file's module body, less launch_ros (not in the wheels), run as it is
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'launch', 'gearbox_sim.launch.py')
    tree = ast.parse(open(path).read())
    body = [n for n in tree.body if not isinstance(n, ast.FunctionDef) and not (
        isinstance(n, ast.ImportFrom) and n.module.split('.')[0] in ('launch', 'launch_ros'))]
    module = {}
    exec(compile(ast.Module(body=body, type_ignores=[]), path, 'exec'), module)
    assert module['PLUGIN'] == plugin('gearbox_sim') and module['TABLE'] is sim.table
    assert set(module['ARGUMENTS']) <= set(sim.table.names())
    (node_call,) = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
                    and getattr(n.func, 'id', '') == 'Node']
    assert {k.arg: ast.unparse(k.value) for k in node_call.keywords
            if k.arg in ('executable', 'name')} == {'executable': 'PLUGIN.executable',
                                                    'name': 'TABLE.node'}


def test_a_time_source_must_be_a_plugin_with_a_clock():
    from condition_monitoring_sim.scenario import ScenarioError, parse_scenario
    raw = {'duration_s': 5, 'time_source': 'recorder',
           'nodes': [{'executable': 'gearbox_sim'}, {'executable': 'recorder'}]}
    with pytest.raises(ScenarioError, match='time_source recorder cannot publish /clock'):
        parse_scenario(raw)
    assert parse_scenario(dict(raw, time_source='gearbox_sim')).time_source == 'gearbox_sim'
