"""The layer contract (.importlinter): imports go downwards only, with no cycles.

Runs import-linter's ``lint-imports`` on the repository as it is, and on a copy with
one upward import added, which it must refuse (so the contract is not vacuous).
"""
import os
import shutil
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(REPO, '.importlinter')
PACKAGES = ('cm_base', 'gearbox_sim', 'compactor_sim', 'diagnostics', 'recording',
            'condition_monitoring_sim')


def lint_imports(root: str, config: str = CONFIG) -> subprocess.CompletedProcess:
    """``lint-imports`` on the packages under ``root`` (found there first on the path)."""
    exe = os.path.join(os.path.dirname(sys.executable), 'lint-imports')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [root] + [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep) if p]))
    return subprocess.run([exe, config, '--no-cache', '--no-logo'], cwd=root, env=env,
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


def test_a_node_package_the_contract_does_not_list_stands_on_cm_base_alone(tmp_path):
    """A node plugin's package that .importlinter does not list (a new simulator is its
    folder and a line of setup.py, e.g. arm_sim) is held to the simulators' rule by a
    contract written here: of ours it imports cm_base only, and nothing below the
    application imports it."""
    from cm_base.plugins import load_plugins
    extra = sorted({p.node_class.split('.')[0] for p in load_plugins().values()}
                   - set(PACKAGES))
    if not extra:
        pytest.skip('every node package is in .importlinter')
    lines = ['[importlinter]', 'root_packages =', *(f'    {p}' for p in (*PACKAGES, *extra))]
    for i, name in enumerate(extra):
        lines += [f'[importlinter:contract:up{i}]', f'name = {name} imports cm_base only',
                  'type = forbidden', 'source_modules =', f'    {name}', 'forbidden_modules =',
                  *(f'    {p}' for p in PACKAGES if p != 'cm_base'),
                  f'[importlinter:contract:down{i}]',
                  f'name = nothing below the application imports {name}',
                  'type = forbidden', 'source_modules =',
                  *(f'    {p}' for p in PACKAGES if p != 'condition_monitoring_sim'),
                  'forbidden_modules =', f'    {name}']
    config = tmp_path / 'extra.importlinter'
    config.write_text('\n'.join(lines) + '\n')
    res = lint_imports(REPO, str(config))
    assert res.returncode == 0, res.stdout + res.stderr
    assert f'{2 * len(extra)} kept, 0 broken.' in res.stdout, res.stdout
