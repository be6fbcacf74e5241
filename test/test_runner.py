"""`cm_sim run` on the compactor scenario: the compactor as the time source, its
smart mode keeping the wall under the limit from the first pass, the bag and report."""
import json
import subprocess

from conftest import executable


def test_compactor_near_wall_scenario_keeps_the_wall_limit(tmp_path):
    out = tmp_path / 's.json'
    r = subprocess.run([executable('cm_sim'), 'run', 'compactor_near_wall', '--duration', '40',
                        '--output', str(tmp_path), '--json', str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    s = json.loads(out.read_text())
    assert abs(s['sim_time_s'] - 40.0) < 0.2
    (c,) = s['compactors']
    assert c['wall_ppv_max_mm_s'] < 40.0          # the node's default wall limit
    assert c['passes'] >= 2 and c['degree_of_compaction'] > 0.85
    assert s['report'].endswith('.png')
    info = subprocess.run([executable('cm_sim'), 'bag', 'info', s['bag']], capture_output=True,
                          text=True, timeout=60)
    assert info.returncode == 0 and '/compactor/density' in info.stdout


def test_run_bad_overrides_are_one_line_exit_2(tmp_path):
    for args, word in ((['--duration', '-5'], '--duration'),
                       (['--real-time-factor', '-1'], '--real-time-factor')):
        r = subprocess.run([executable('cm_sim'), 'run', 'healthy', '--output', str(tmp_path),
                            *args], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert r.stderr.strip().count('\n') == 0 and word in r.stderr, r.stderr
    assert not any(tmp_path.iterdir())              # refused before anything ran
