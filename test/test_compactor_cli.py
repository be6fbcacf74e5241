"""``cm_sim compactor``: offline comparison table and one-line errors."""
from condition_monitoring_sim.cli import main


def test_compactor_table(capsys):
    assert main(['compactor', '--passes', '1', '--fixed', '30,1.2,1.0', '--nx', '40']) == 0
    out = capsys.readouterr().out
    assert 'smart' in out and 'fixed 30 Hz 1.2 mm 1 m/s' in out and 'PPV mm/s' in out


def test_compactor_bad_arguments(capsys):
    assert main(['compactor', '--fixed', '30,5,1']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'amplitude_mm' in err[0]
    assert main(['compactor', '--target', '1.5']) == 2
