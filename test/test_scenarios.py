"""Scenario files: the library loads, and a malformed file gives one clear error."""
import subprocess

import pytest

from condition_monitoring_sim.scenario import (ScenarioError, list_scenarios, load_scenario,
                                               parse_scenario)
from conftest import executable

LIBRARY = {'healthy', 'uniform_crack', 'single_planet_crack', 'backlash', 'rattle',
           'compactor_near_wall', 'demo'}


def test_library_has_the_promised_scenarios_and_all_load():
    assert LIBRARY <= set(list_scenarios())
    for name in list_scenarios():
        sc = load_scenario(name)
        assert sc.duration_s > 0 and sc.nodes
        assert all(0 <= e.at_s <= sc.duration_s for e in sc.events)
        if sc.time_source:
            assert sc.node(sc.time_source).executable in ('gearbox_sim', 'compactor_sim')


def test_uniform_crack_is_table_2():
    sc = load_scenario('uniform_crack')
    crack = sc.first_event('crack')
    assert crack.set == {'mesh_stiffness_factor': 0.8} and crack.node == 'gearbox_sim'


@pytest.mark.parametrize('raw, words', [
    ([1, 2], 'mapping'),
    ({'duration_s': 'long', 'nodes': [{'executable': 'gearbox_sim'}]}, 'duration_s must be a number'),
    ({'duration_s': 10, 'nodes': []}, 'no nodes'),
    ({'duration_s': 10, 'nodes': [{'executable': 'turbine_sim'}]}, 'unknown executable'),
    ({'duration_s': 10, 'nodes': [{'executable': 'gearbox_sim'}],
      'events': [{'at_s': 20, 'node': 'gearbox_sim', 'set': {}}]}, 'after the end'),
    ({'duration_s': 10, 'nodes': [{'executable': 'gearbox_sim'}],
      'events': [{'at_s': 2, 'node': 'gb2/gearbox_sim', 'set': {}}]}, 'no node'),
    ({'duration_s': 10, 'nodes': [{'executable': 'gearbox_sim'}, {'executable': 'gearbox_sim'}]},
     'same name'),
    ({'duration_s': 10, 'colour': 'red', 'nodes': [{'executable': 'gearbox_sim'}]}, 'unknown key'),
])
def test_malformed_scenarios_are_refused_with_a_reason(raw, words):
    with pytest.raises(ScenarioError, match=words):
        parse_scenario(raw)


def test_cm_sim_run_bad_scenario_is_one_line(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('duration_s: [\n')
    for arg in (str(bad), 'no_such_scenario'):
        r = subprocess.run([executable('cm_sim'), 'run', arg], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and 'error' in lines[0], r.stderr


def test_cm_sim_run_list_names_the_library():
    r = subprocess.run([executable('cm_sim'), 'run', '--list'], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0
    for name in LIBRARY:
        assert name in r.stdout


def test_launch_plan_mirrors_what_cm_sim_run_starts():
    from condition_monitoring_sim.scenario import launch_plan
    sc = load_scenario('uniform_crack')
    nodes, timed = launch_plan(sc, epoch_s=1000.0)
    by_exe = {n['executable']: n for n in nodes}
    gb = by_exe['gearbox_sim']['parameters']
    assert gb['publish_clock'] is True and gb['real_time_factor'] == sc.real_time_factor
    assert gb['epoch_s'] == 1000.0 and gb['noise_rel'] == 0.05
    assert by_exe['diagnostics']['parameters']['use_sim_time'] is True
    assert timed == [(30 / sc.real_time_factor, 'gearbox_sim', {'mesh_stiffness_factor': 0.8})]


def test_scenario_launch_file_is_valid_python_installed_with_the_package():
    import ast
    import os
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with open(os.path.join(here, 'launch', 'scenario.launch.py')) as f:
        tree = ast.parse(f.read())
    assert 'generate_launch_description' in {n.name for n in tree.body
                                             if isinstance(n, ast.FunctionDef)}


def test_runner_and_launch_take_node_parameters_from_one_place():
    """cm_sim run (managed by lifecycle) starts each node with what the launch file gives
    it, plus autostart false and the time source's hold at the first event."""
    from condition_monitoring_sim.scenario import launch_plan, node_parameters
    for name in LIBRARY:
        sc = load_scenario(name)
        nodes, _ = launch_plan(sc, epoch_s=5.0)
        for spec, launched in zip(sc.nodes, nodes):
            managed = node_parameters(sc, spec, 5.0, record_path='x.mcap', managed=True)
            assert managed.pop('autostart') is False
            if spec.executable == 'recorder':
                assert managed.pop('output') == 'x.mcap'
            if spec.path == sc.time_source:
                first = sc.events[0].at_s if sc.events else sc.duration_s
                assert managed.pop('pause_at_s') == first
            assert managed == launched['parameters'], (name, spec.path)


def test_every_scenario_takes_its_parameters_from_a_params_file():
    import os
    import yaml
    from condition_monitoring_sim.scenario import SCENARIO_DIR, find_params_file
    for name in LIBRARY:
        with open(os.path.join(SCENARIO_DIR, name + '.yaml')) as f:
            raw = yaml.safe_load(f)
        assert raw['params_file'] == f'{name}.yaml'
        assert all('params' not in n for n in raw['nodes']), name    # no second format
        path = find_params_file(raw['params_file'])
        assert os.path.basename(os.path.dirname(path)) == 'config'
        with open(path) as f:
            doc = yaml.safe_load(f)
        sc = load_scenario(name)
        for spec in sc.nodes:
            entry = doc.get('/' + spec.path, {}).get('ros__parameters', {})
            assert spec.params == entry, (name, spec.path)


def test_params_file_is_what_a_ros_node_reads(node_process, ros_node):
    """`--ros-args --params-file config/healthy.yaml` gives the node the scenario's values
    (rcl's own YAML parser, not ours)."""
    import os
    from hardening_support import get_parameter
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    path = os.path.join(here, 'config', 'healthy.yaml')
    gear = node_process('gearbox_sim', args=[], ros_args=['--params-file', path, '-p',
                                                          'autostart:=false'])
    diag = node_process('diagnostics', ros_args=['--params-file', path, '-p', 'autostart:=false'])
    sc = load_scenario('healthy')
    for spec in sc.nodes:
        if spec.executable == 'recorder':
            continue
        for k, v in spec.params.items():
            assert get_parameter(ros_node, spec.path, k) == v, (spec.path, k, gear.output(),
                                                               diag.output())


def test_missing_params_file_is_refused_with_a_reason(tmp_path):
    from condition_monitoring_sim.scenario import parse_scenario
    with pytest.raises(ScenarioError, match='params file .nowhere.yaml. not found'):
        parse_scenario({'duration_s': 1, 'params_file': 'nowhere.yaml',
                        'nodes': [{'executable': 'gearbox_sim'}]})
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/gearbox_sim: {seed: 1}\n')
    with pytest.raises(ScenarioError, match='ros__parameters'):
        parse_scenario({'duration_s': 1, 'params_file': str(bad),
                        'nodes': [{'executable': 'gearbox_sim'}]})


def test_python_m_cli_error_is_one_line():
    """`python -m condition_monitoring_sim.cli` runs cli.py as __main__: its CliError must
    be the one the sub-commands raise (one line, exit 2, no traceback)."""
    import sys
    res = subprocess.run([sys.executable, '-m', 'condition_monitoring_sim.cli', 'run', 'nosuch'],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and 'no scenario' in lines[0] and 'Traceback' not in res.stderr
