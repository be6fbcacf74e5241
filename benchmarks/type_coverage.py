"""Type hints on public functions and methods, per package: fully annotated / total.

A function counts as public when neither it nor its class starts with '_' (dunder methods
count, as mypy checks them too); fully annotated means a return annotation and one on
every parameter but ``self``/``cls``. Nested functions are left out. Run from the
repository: ``./run python benchmarks/type_coverage.py``.
"""
import ast
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ('cm_base', 'gearbox_sim', 'compactor_sim', 'diagnostics', 'recording',
            'condition_monitoring_sim')


def _public(name: str) -> bool:
    """Whether ``name`` is public ('__init__'-style dunders are)."""
    return not name.startswith('_') or (name.startswith('__') and name.endswith('__'))


def _annotated(fn: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> bool:
    """Whether ``fn`` has a return annotation and one on every parameter but self/cls."""
    a = fn.args
    params = a.posonlyargs + a.args + a.kwonlyargs
    if method and params and not any(isinstance(d, ast.Name) and d.id == 'staticmethod'
                                     for d in fn.decorator_list):
        params = params[1:]
    params += [p for p in (a.vararg, a.kwarg) if p is not None]
    return fn.returns is not None and all(p.annotation is not None for p in params)


def count(path: str) -> tuple[int, int]:
    """Return (fully annotated, total) public functions and methods of one file."""
    tree = ast.parse(open(path, encoding='utf-8').read(), path)
    done = total = 0

    def visit(body: list[ast.stmt], method: bool) -> None:
        nonlocal done, total
        for node in body:
            if isinstance(node, ast.ClassDef) and _public(node.name):
                visit(node.body, True)
            elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and _public(node.name):
                total += 1
                done += _annotated(node, method)
    visit(tree.body, False)
    return done, total


def main() -> int:
    """Print one row per package and the sum."""
    all_done = all_total = 0
    print(f'{"package":28s} {"annotated":>9s} {"public":>7s} {"share":>7s}')
    for package in PACKAGES:
        done = total = 0
        for folder, _, files in os.walk(os.path.join(ROOT, package)):
            for name in sorted(files):
                if name.endswith('.py'):
                    d, t = count(os.path.join(folder, name))
                    done, total = done + d, total + t
        all_done, all_total = all_done + done, all_total + total
        print(f'{package:28s} {done:9d} {total:7d} {100.0 * done / max(total, 1):6.1f} %')
    print(f'{"all":28s} {all_done:9d} {all_total:7d} {100.0 * all_done / max(all_total, 1):6.1f} %')
    return 0


if __name__ == '__main__':
    sys.exit(main())
