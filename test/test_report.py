"""The report image: drawn from a real recording, with the fault onset found from the truth,
and its channel-health strip coloured where a channel was faulty."""
import os
import subprocess

import numpy as np

from condition_monitoring_sim.report import load_series
from conftest import executable

HERE = os.path.dirname(os.path.abspath(__file__))
SAMPLE = os.path.join(HERE, '..', 'bags', 'sample_gearbox_crack.mcap')


def test_series_of_the_sample_bag_show_the_table_2_drop_at_4_s():
    d = load_series(SAMPLE)['diagnostics']
    assert abs(d['onset_s'] - 4.0) < 0.1
    first, last = d['truth'][0][1], d['truth'][-1][1]
    for key in ('mode_1_hz', 'mode_3_hz', 'mode_4_hz'):
        assert abs(last[key] / first[key] - 0.8 ** 0.5) < 1e-3   # f ~ sqrt(k), paper Table 2


def test_the_panels_are_the_plugins_in_plugin_order():
    """The diagnostics' and the compactor's panels, two to a row, the wide strip last: the
    13 x 11 in image of five panels."""
    import matplotlib.pyplot as plt

    from condition_monitoring_sim.report import draw_report, panel_rows, report_sections
    rows = panel_rows(report_sections())
    assert [[(exe, p.title) for exe, p in row] for row in rows] == [
        [('diagnostics', 'tracked modal frequencies'),
         ('diagnostics', 'estimated FRF, input torque to angular vibration')],
        [('compactor_sim', 'soil density at the end'),
         ('compactor_sim', 'compaction over time (grey: passes)')],
        [('diagnostics', 'channel health (sensor health of the diagnostics node)')]]
    fig = draw_report(SAMPLE)
    assert np.allclose(fig.get_size_inches(), (13.0, 11.0))
    empty = {ax.get_title() for ax in fig.axes if ax.texts}
    assert empty == {'estimated FRF, input torque to angular vibration',
                     'soil density at the end', 'compaction over time (grey: passes)',
                     'channel health (sensor health of the diagnostics node)'}   # gearbox only
    plt.close(fig)


def test_cm_sim_report_writes_a_png(tmp_path):
    out = tmp_path / 'report.png'
    r = subprocess.run([executable('cm_sim'), 'report', SAMPLE, '--output', str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with open(out, 'rb') as f:
        assert f.read(8) == b'\x89PNG\r\n\x1a\n'
    assert os.path.getsize(out) > 20_000


def test_cm_sim_report_of_a_non_bag_is_one_line(tmp_path):
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not an mcap file at all')
    for path in (str(junk), str(tmp_path / 'missing.mcap')):
        r = subprocess.run([executable('cm_sim'), 'report', path], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 2
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def _health_bag(path):
    """A real MCAP with the diagnostics node's statuses every 0.5 s for 60 s, one per
    task as the node publishes them: three channels judged by its sensor health task,
    ch1 'gain step' from 20 s to 40 s, ch2 'missing' from 50 s on; a second node's
    sensor health (all missing) that the report must not mix in."""
    from diagnostic_msgs.msg import DiagnosticArray

    from cm_base.messages import make_status
    from recording.writer import BagWriter
    bag = BagWriter(str(path))
    for k in range(121):
        t = 0.5 * k
        faults = ['sensor ch1: gain step x10 at 20.0 s'] if 20.0 <= t < 40.0 else []
        faults += ['sensor ch2: missing 2 % of samples at 50.0 s'] if t >= 50.0 else []
        modal = make_status('gb/diagnostics: modal tracking', 'gb1', 'OK', 'modes at baseline',
                            {'mode_1_hz': 150.0})
        st = make_status('gb/diagnostics: sensor health', 'gb1', 'WARN' if faults else 'OK',
                         '; '.join(faults), {'sensor_health': 'WARN' if faults else 'OK',
                                             'sensor_channels': 'ch0,ch1,ch2',
                                             'sensor_faults': '; '.join(faults)})
        other = make_status('gb2/diagnostics: sensor health', 'gb2', 'WARN',
                            'sensor ch0: missing 100 % of samples at 0.0 s',
                            {'sensor_channels': 'ch0,ch1,ch2',
                             'sensor_faults': 'sensor ch0: missing 100 % of samples at 0.0 s'})
        bag.write_message('/diagnostics', DiagnosticArray(status=[modal, st, other]),
                          log_time_ns=int(1e9 * (1000.0 + t)))
    bag.close()
    return str(path)


def test_channel_health_strip_colours_a_faulty_span_where_it_was(tmp_path):
    """Drawn from a real bag: the pixel at (30 s, ch1) is the gain-step colour, (10 s,
    ch1) and (30 s, ch0) healthy, (55 s, ch2) missing; the report image carries it."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb

    from condition_monitoring_sim.report import make_report
    from diagnostics.report_panels import HEALTH_COLOURS, draw_health_strip
    bag = _health_bag(tmp_path / 'health.mcap')
    d = load_series(bag)['diagnostics']
    assert [c for c in d['health'][0][1]] == ['ch0', 'ch1', 'ch2'] and len(d['health']) == 121
    assert not any(h[2].get('ch0') for h in d['health'])     # gb2's faults are gb2's
    assert [lv for _, lv in d['levels']] == [0] * 121       # modal tracking's level: OK
    fig, ax = plt.subplots(figsize=(8, 2))
    mesh = draw_health_strip(ax, d['health'])
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    height = rgba.shape[0]

    def colour_at(t_s, row):
        x, y = ax.transData.transform((t_s, row + 0.5))
        return tuple(rgba[int(round(height - y)), int(round(x)), :3] / 255.0)

    def near(c, name):
        return np.allclose(c, to_rgb(HEALTH_COLOURS[name]), atol=0.02)
    assert near(colour_at(30.0, 1), 'gain step'), colour_at(30.0, 1)
    assert near(colour_at(10.0, 1), 'healthy') and near(colour_at(45.0, 1), 'healthy')
    assert near(colour_at(30.0, 0), 'healthy') and near(colour_at(55.0, 2), 'missing')
    assert mesh.get_array().reshape(3, -1)[1].tolist().count(list(HEALTH_COLOURS).index(
        'gain step')) == 40                       # 40 statuses of 0.5 s: 20-40 s
    plt.close(fig)
    png = make_report(bag, str(tmp_path / 'report.png'))
    img = plt.imread(png)[..., :3]
    orange = np.all(np.abs(img - to_rgb(HEALTH_COLOURS['gain step'])) < 0.02, axis=-1)
    assert orange.sum() > 500, orange.sum()       # the strip's faulty span, drawn
