"""The layer contract (.importlinter): imports go downwards only, with no cycles.

Runs import-linter's ``lint-imports`` on the repository as it is, and on a copy with
one upward import added, which it must refuse (so the contract is not vacuous).
"""
import os
import shutil
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(REPO, '.importlinter')
PACKAGES = ('cm_base', 'gearbox_sim', 'compactor_sim', 'diagnostics', 'recording',
            'condition_monitoring_sim')


def lint_imports(root: str) -> subprocess.CompletedProcess:
    """``lint-imports`` on the packages under ``root`` (found there first on the path)."""
    exe = os.path.join(os.path.dirname(sys.executable), 'lint-imports')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [root] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    return subprocess.run([exe, CONFIG, '--no-cache', '--no-logo'], cwd=root, env=env,
                          capture_output=True, text=True, timeout=300)


def test_the_layers_hold():
    res = lint_imports(REPO)
    assert res.returncode == 0, res.stdout + res.stderr
    assert ' kept, 0 broken.' in res.stdout, res.stdout


def test_an_upward_import_breaks_the_contract(tmp_path):
    for name in PACKAGES:
        shutil.copytree(os.path.join(REPO, name), tmp_path / name,
                        ignore=shutil.ignore_patterns('__pycache__'))
    errors = tmp_path / 'cm_base' / 'errors.py'
    errors.write_text(errors.read_text() + '\nfrom condition_monitoring_sim import tables\n')
    res = lint_imports(str(tmp_path))
    assert res.returncode != 0, res.stdout + res.stderr
    assert 'cm_base.errors -> condition_monitoring_sim.tables' in res.stdout, res.stdout
