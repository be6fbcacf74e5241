"""The report image: drawn from a real recording, with the fault onset found from the truth."""
import os
import subprocess

from condition_monitoring_sim.report import load_series
from conftest import executable

HERE = os.path.dirname(os.path.abspath(__file__))
SAMPLE = os.path.join(HERE, '..', 'bags', 'sample_gearbox_crack.mcap')


def test_series_of_the_sample_bag_show_the_table_2_drop_at_4_s():
    d = load_series(SAMPLE)
    assert abs(d['onset_s'] - 4.0) < 0.1
    first, last = d['truth'][0][1], d['truth'][-1][1]
    for key in ('mode_1_hz', 'mode_3_hz', 'mode_4_hz'):
        assert abs(last[key] / first[key] - 0.8 ** 0.5) < 1e-3   # f ~ sqrt(k), paper Table 2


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
