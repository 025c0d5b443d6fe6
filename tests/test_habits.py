"""The habits issue 14 asks to keep: annotated public functions, deterministic test seeds.

(ruff's lint and format and import-linter's layer contract run in tools/run_tests.sh.)"""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ('wind_node', 'msgs_adapters')


def _public_functions(tree: ast.Module):
    """(qualified name, node) of every public function and method: not under a private scope."""

    def walk(body, prefix, private):
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                dunder = node.name.startswith('__') and node.name.endswith('__')
                hidden = private or (node.name.startswith('_') and not dunder)
                if not hidden:
                    yield prefix + node.name, node
                # functions nested in a function are its implementation, not an interface
            elif isinstance(node, ast.ClassDef):
                yield from walk(node.body, prefix + node.name + '.', private or node.name.startswith('_'))
            elif isinstance(node, (ast.If, ast.Try)):
                yield from walk(node.body, prefix, private)

    yield from walk(tree.body, '', False)


def _missing(node) -> list:
    a = node.args
    args = [*a.posonlyargs, *a.args, *a.kwonlyargs]
    if args and args[0].arg in ('self', 'cls'):
        args = args[1:]
    out = [x.arg for x in args if x.annotation is None]
    out += [f'*{x.arg}' for x in (a.vararg, a.kwarg) if x is not None and x.annotation is None]
    if node.returns is None:
        out.append('return')
    return out


def test_public_functions_are_annotated():
    gaps = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob('*.py')):
            tree = ast.parse(path.read_text(), str(path))
            for name, node in _public_functions(tree):
                miss = _missing(node)
                if miss:
                    gaps.append(f'{path.relative_to(ROOT)}:{node.lineno} {name}: {", ".join(miss)}')
    assert not gaps, f'{len(gaps)} public functions lack annotations:\n' + '\n'.join(gaps[:60])


def test_the_checker_sees_a_gap():
    tree = ast.parse(
        'def f(x, y: int) -> int: ...\nclass A:\n    def g(self) -> None: ...\n'
        '    def _h(self, z): ...\ndef _p(q): ...\n'
    )
    found = {n: _missing(f) for n, f in _public_functions(tree)}
    assert found == {'f': ['x'], 'A.g': []}


def test_test_seeds_do_not_hash_strings():
    """hash() of a str changes with PYTHONHASHSEED: a seed made from it is not reproducible."""
    rx = re.compile(r'(?<![\w.])hash\(')
    hits = [
        f'{p.relative_to(ROOT)}:{i}'
        for p in sorted((ROOT / 'tests').rglob('*.py'))
        if p.name != Path(__file__).name
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if rx.search(line.split('#')[0])
    ]
    assert not hits, hits
