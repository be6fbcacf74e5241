"""`cm_sim analyze BAG`: the diagnostics' monitor run offline over a recording."""
import json
import os
import subprocess

from conftest import executable

SAMPLE = os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'bags',
                      'sample_gearbox_crack.mcap')


def test_analyze_sample_bag_sees_the_crack_after_4_s():
    r = subprocess.run([executable('cm_sim'), 'analyze', SAMPLE, '--window-s', '2',
                        '--nperseg', '2048', '--json'], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    windows = [json.loads(line) for line in r.stdout.splitlines()]
    t0 = windows[0]['t_end_s'] - 2.0
    before = [w for w in windows if w['t_end_s'] - t0 <= 4.0]
    assert before and all(w['level'] == 'OK' for w in before)
    assert windows[-1]['level'] in ('WARN', 'ERROR')
    assert abs(windows[-1]['stiffness_ratio_estimate'] - 0.8) < 0.03     # Table 2 factor


def test_analyze_bag_without_the_topic_is_one_line():
    r = subprocess.run([executable('cm_sim'), 'analyze', SAMPLE, '--topic', '/nowhere'],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
