"""The static checks of .ci/run in the suite: ruff (ruff.toml) and mypy (mypy.ini).

Each runs on the repository as it is, and on a small tree in a temporary folder with a
known fault, which it must report (so the strict tier and the docstring rules are in
force where the configuration says, not vacuous).
"""
import os
import shutil
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)
UNTYPED = 'def double(x):\n    return 2 * x\n'


def run(tool: str, args: list, cwd: str) -> subprocess.CompletedProcess:
    """``tool`` of this environment with ``args`` in ``cwd``."""
    return subprocess.run([os.path.join(BIN, tool)] + args, cwd=cwd, capture_output=True,
                          text=True, timeout=600)


def tree(root, files: dict) -> None:
    """Write ``files`` (relative path -> text) under ``root``, packages with __init__."""
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        (path.parent / '__init__.py').write_text('"""A package."""\n')
        path.write_text(text)


def test_ruff_passes_on_the_tree():
    res = run('ruff', ['check', '.'], REPO)
    assert res.returncode == 0, res.stdout + res.stderr


def test_mypy_passes_on_the_tree():
    res = run('mypy', ['--config-file', os.path.join(REPO, 'mypy.ini')], REPO)
    assert res.returncode == 0, res.stdout + res.stderr
    assert res.stdout.startswith('Success: no issues found'), res.stdout


def test_mypy_is_strict_on_the_base_and_loose_on_the_application(tmp_path):
    tree(tmp_path, {'cm_base/extra.py': UNTYPED,
                    'condition_monitoring_sim/extra.py':
                        UNTYPED + 'count: int = "many"\n'})
    res = run('mypy', ['--config-file', os.path.join(REPO, 'mypy.ini'),
                       '--cache-dir', str(tmp_path / 'cache'),
                       'cm_base', 'condition_monitoring_sim'], str(tmp_path))
    assert res.returncode == 1, res.stdout + res.stderr
    errors = [line for line in res.stdout.splitlines() if ': error:' in line]
    assert any(e.startswith('cm_base/extra.py:1:') and '[no-untyped-def]' in e
               for e in errors), res.stdout
    # the application may leave hints out, but its typed lines are still checked
    assert not any(e.startswith('condition_monitoring_sim/extra.py:1:') for e in errors), \
        res.stdout
    assert any(e.startswith('condition_monitoring_sim/extra.py:3:') and '[assignment]' in e
               for e in errors), res.stdout


def test_ruff_wants_numpy_docstrings_in_the_cores_only(tmp_path):
    shutil.copy(os.path.join(REPO, 'ruff.toml'), tmp_path / 'ruff.toml')
    tree(tmp_path, {'gearbox_sim/model.py': UNTYPED,
                    'condition_monitoring_sim/cli.py': UNTYPED})
    res = run('ruff', ['check', '--no-cache', '--output-format', 'concise', '.'],
              str(tmp_path))
    assert res.returncode == 1, res.stdout + res.stderr
    assert 'gearbox_sim/model.py:1:1: D100' in res.stdout, res.stdout
    assert 'gearbox_sim/model.py:1:5: D103' in res.stdout, res.stdout
    assert 'condition_monitoring_sim/cli.py' not in res.stdout, res.stdout
