"""The nodes' parameter tables: defaults read from the cores, checks with reasons, the
README's tables current, descriptors (ranges) visible to a describe_parameters client."""
import subprocess

import pytest

from cm_base.params import ParameterError
from condition_monitoring_sim.tables import all_tables, table


def test_defaults_come_from_the_core_config_classes():
    from compactor_sim.runtime import RunConfig
    from diagnostics.monitor import MonitorConfig
    from gearbox_sim.model import GearboxParams
    gb, dg, cp = table('gearbox_sim'), table('diagnostics'), table('compactor_sim')
    assert gb['sun_inertia'].default == GearboxParams().sun_inertia
    assert gb['ring_teeth'].default == GearboxParams().ring_teeth
    cfg = MonitorConfig()
    for name in ('window_s', 'overlap', 'warn_shift_percent', 'error_shift_percent',
                 'significance_alpha', 'raise_windows', 'clear_windows', 'hysteresis'):
        assert dg[name].default == getattr(cfg, name), name
    assert dg['nperseg'].default == 0 and cfg.nperseg is None     # derived from the stream
    assert cp['grid_nx'].default == RunConfig().nx
    assert cp['drum_mass_kg'].default == RunConfig().drum_mass_kg


def test_every_table_is_consistent():
    for t in all_tables():
        t.validate(t.defaults())          # the defaults pass the node's own checks
        for p in t:
            assert p.description and p.kind, p.name
            if p.range is not None and p.default is not None:
                lo, hi = p.range
                assert lo <= p.default <= hi, (t.node, p.name)


@pytest.mark.parametrize('node,change,words', [
    ('diagnostics', {'warn_shift_percent': 6.0}, 'below error_shift_percent'),
    ('diagnostics', {'nperseg': 1001}, 'even'),
    ('diagnostics', {'method': 'fft'}, 'one of auto, frf, ssi'),
    ('diagnostics', {'input_type': 'joint_state'}, 'needs joint_names'),
    ('compactor_sim', {'amplitude_mm': 0.1}, 'amplitude_mm'),
    ('compactor_sim', {'grid_nx': 20, 'wall_gap_m': 5.0}, 'grid too short'),
    ('gearbox_sim', {'mesh_wave': 'square'}, 'one of rectangular, cosine'),
    ('gearbox_sim', {'crack_depth': 1.5}, 'crack_depth = 1.5 outside [0, 1]'),
    ('recorder', {'compression': 'gzip'}, 'one of zstd, lz4, none'),
])
def test_impossible_values_refused_with_the_reason(node, change, words):
    t = table(node)
    with pytest.raises(ParameterError) as info:
        t.validate({**t.defaults(), **change})
    assert words in str(info.value)


def test_readme_tables_are_current():
    from condition_monitoring_sim.cli import main
    assert main(['params', '--check-readme']) == 0, 'run: cm_sim params --write-readme'


def test_readme_check_catches_a_stale_table(tmp_path):
    import os
    from condition_monitoring_sim.cli import main
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    text = open(os.path.join(here, 'README.md')).read()
    stale = tmp_path / 'README.md'
    stale.write_text(text.replace('| `window_s` | double | 10.0 |', '| `window_s` | double | 12.0 |'))
    assert stale.read_text() != text
    assert main(['params', '--check-readme', '--readme-path', str(stale)]) == 1
    assert main(['params', '--write-readme', '--readme-path', str(stale)]) == 0
    assert stale.read_text() == text


@pytest.mark.parametrize('exe', ['gearbox_sim', 'diagnostics', 'compactor_sim', 'recorder',
                                 'player'])
def test_help_is_the_table(exe):
    from conftest import executable
    res = subprocess.run([executable(exe), '--help'], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    for p in table(exe):
        assert f'  {p.name}' in res.stdout, p.name


def test_descriptors_visible_to_describe_parameters(node_process, ros_node):
    """What `ros2 param describe` shows: range, read-only, unit and choices in the text."""
    from rcl_interfaces.srv import DescribeParameters
    from cm_base.remote import call_service
    proc = node_process('diagnostics', params={'publish_period_s': 0.5},
                        ros_args=['-r', '__ns:=/describe'])
    try:
        res = call_service(ros_node, DescribeParameters, '/describe/diagnostics/describe_parameters',
                           DescribeParameters.Request(names=['window_s', 'method',
                                                             'warn_shift_percent', 'raise_windows']))
    except TimeoutError as exc:
        raise AssertionError(f'{exc}: {proc.output()}') from None
    d = {x.name: x for x in res.descriptors}
    r = d['window_s'].floating_point_range[0]
    assert (r.from_value, r.to_value) == table('diagnostics')['window_s'].range
    assert '[s]' in d['window_s'].description
    assert 'ssi' in d['method'].additional_constraints
    i = d['raise_windows'].integer_range[0]
    assert (i.from_value, i.to_value) == (1, 100)
    assert not d['warn_shift_percent'].read_only


def test_cores_and_tables_import_no_rclpy():
    """The numerical cores, the bag format (with its QoS YAML) and the parameter tables
    run without ROS: importing them loads no rclpy."""
    import sys
    code = ('import sys; import gearbox_sim.simulator, diagnostics.monitor, compactor_sim.runtime, '
            'recording.reader, recording.writer, recording.split_writer, '
            'recording.recovery, recording.qos, cm_base.params, '
            'cm_base.status, condition_monitoring_sim.scenario; '
            'from condition_monitoring_sim.tables import all_tables; all_tables(); '
            'bad = sorted(m for m in sys.modules if m.split(".")[0] == "rclpy"); '
            'print(bad); sys.exit(1 if bad else 0)')
    res = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


def test_whole_numbers_for_double_parameters_become_floats():
    """`--diag-param hop_s=2` reads 2 as an integer, which ROS refuses for a double."""
    from condition_monitoring_sim.runner import fleet_scenario
    from condition_monitoring_sim.scenario import node_parameters
    typed = table('diagnostics').typed({'hop_s': 2, 'raise_windows': 3, 'baseline_hz': [150, 2.5],
                                        'method': 'frf'})
    assert typed == {'hop_s': 2.0, 'raise_windows': 3, 'baseline_hz': [150.0, 2.5],
                     'method': 'frf'}
    assert type(typed['hop_s']) is float and type(typed['raise_windows']) is int
    sc = fleet_scenario(1, 10.0, extra_diag={'hop_s': 2})
    diag = next(n for n in sc.nodes if n.executable == 'diagnostics')
    assert type(node_parameters(sc, diag)['hop_s']) is float
