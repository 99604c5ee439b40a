"""The README documents what the package has: parameter tables and executables."""

import ast
from pathlib import Path
import sys

import yaml

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / 'scripts'))

import param_tables  # noqa: E402, I100 (a script of the repository, not a package)


def test_parameter_tables_match_the_parameter_specs(monkeypatch):
    monkeypatch.chdir(REPO)
    readme = (REPO / 'README.md').read_text()
    for node in param_tables.NODES:
        assert param_tables.table(node) in readme, (
            f'README parameter table of {node} is out of date: '
            f'run .venv/bin/python scripts/param_tables.py {node}')


def test_the_shipped_parameter_files_hold_only_accepted_values():
    for node in param_tables.NODES:
        assert param_tables.check_parameter_file(node) == [], node


def test_the_parameter_file_check_finds_what_a_node_would_refuse(tmp_path):
    path = tmp_path / 'bad.param.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'rate': 100,                  # an int for a double parameter: rclpy refuses it
        'retries': 11,                # beyond 0..10
        'device_ids': 1,              # not an array
        'motor_limits': [-1.0, 1.0],  # fine
        'rates': 50.0,                # no such parameter
    }}}))
    problems = param_tables.check_parameter_file('qbmove_driver', path)
    assert sorted(p.split(':')[0] for p in problems) == ['device_ids', 'rate', 'rates', 'retries']


def test_every_executable_is_documented():
    tree = ast.parse((REPO / 'setup.py').read_text())
    scripts = next(node for node in ast.walk(tree) if isinstance(node, ast.Dict)
                   and any(getattr(k, 'value', None) == 'console_scripts' for k in node.keys))
    entries = [ast.literal_eval(e) for e in scripts.values[0].elts]
    readme = (REPO / 'README.md').read_text()
    for entry in entries:
        name = entry.split('=')[0].strip()
        assert f'`{name}' in readme, f'README does not mention {name}'
