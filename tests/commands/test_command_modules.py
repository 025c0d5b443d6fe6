"""Every `windcomp` subcommand is one module of wind_node.commands with exactly two public
functions, `add_arguments(parser)` and `main(args) -> int`, and no command module imports another
(what several share is in wind_node.commands itself or below)."""

import argparse
import ast
import importlib
from pathlib import Path

import pytest

from wind_node import cli

COMMANDS_DIR = Path(cli.__file__).parent / 'commands'


def _tree(module):
    return ast.parse((COMMANDS_DIR / f'{module}.py').read_text())


@pytest.mark.parametrize('name', sorted(cli.SUBCOMMANDS))
def test_two_public_functions(name):
    module = cli.SUBCOMMANDS[name][0]
    tree = _tree(module)
    public = sorted(
        n.name
        for n in tree.body
        if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and not n.name.startswith('_')
    )
    assert public == ['add_arguments', 'main'], (module, public)
    mod = importlib.import_module(f'wind_node.commands.{module}')
    p = argparse.ArgumentParser(prog=f'windcomp {name}')
    assert mod.add_arguments(p) is None
    assert p.format_help().count('\n') > 2  # it added options


def test_every_module_is_a_subcommand_and_none_imports_another():
    modules = {m for m, _ in cli.SUBCOMMANDS.values()}
    files = {p.stem for p in COMMANDS_DIR.glob('*.py')} - {'__init__'}
    assert files == modules
    for module in modules:
        for node in ast.walk(_tree(module)):
            names = []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module] + [f'{node.module}.{a.name}' for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            hits = [
                n for n in names if n.rsplit('.', 1)[-1] in modules and n.startswith('wind_node.commands')
            ]
            assert not hits, (module, hits)


def test_help_lists_the_table(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(['--help'])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name in cli.SUBCOMMANDS:
        assert name in out
