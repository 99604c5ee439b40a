"""The README documents what the package has: parameter tables and executables."""

import ast
from pathlib import Path
import sys

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / 'scripts'))

import param_tables  # noqa: E402 (a script of the repository, not a package)


def test_parameter_tables_match_the_parameter_files(monkeypatch):
    monkeypatch.chdir(REPO)
    readme = (REPO / 'README.md').read_text()
    for node in param_tables.NODES:
        assert param_tables.table(node) in readme, (
            f'README parameter table of {node} is out of date: '
            f'run .venv/bin/python scripts/param_tables.py {node}')


def test_every_executable_is_documented():
    tree = ast.parse((REPO / 'setup.py').read_text())
    scripts = next(node for node in ast.walk(tree) if isinstance(node, ast.Dict)
                   and any(getattr(k, 'value', None) == 'console_scripts' for k in node.keys))
    entries = [ast.literal_eval(e) for e in scripts.values[0].elts]
    readme = (REPO / 'README.md').read_text()
    for entry in entries:
        name = entry.split('=')[0].strip()
        assert f'`{name}' in readme, f'README does not mention {name}'
