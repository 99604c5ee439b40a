"""package.xml declares every package the code imports (rosdep installs what it lists)."""

import ast
from pathlib import Path
import sys
import xml.etree.ElementTree as ET

REPO = Path(__file__).resolve().parents[2]
#: Python modules that are not ROS packages -> their rosdep keys.
PYTHON_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'serial': 'python3-serial',
               'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm',
               'yaml': 'python3-yaml', 'rosbags': 'python3-rosbags-pip',
               'numba': 'python3-numba'}


def imported_top_levels(paths):
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                yield from (alias.name.split('.')[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and not node.level:
                yield node.module.split('.')[0]


def declared(kind):
    return {e.text for e in ET.parse(REPO / 'package.xml').getroot().iter(kind)}


def test_every_imported_package_is_an_exec_depend():
    sources = [*(REPO / 'vsa_ros').rglob('*.py'), *(REPO / 'launch').glob('*.py')]
    modules = set(imported_top_levels(sources)) - set(sys.stdlib_module_names) - {'vsa_ros'}
    missing = sorted(PYTHON_KEYS.get(m, m) for m in modules
                     if PYTHON_KEYS.get(m, m) not in declared('exec_depend'))
    assert missing == []


def test_every_test_import_is_a_test_depend_or_exec_depend():
    sources = list((REPO / 'test').rglob('*.py'))
    local = {p.stem for p in sources} | {'vsa_ros', 'vsa_test_support', 'param_tables'}
    keys = {**PYTHON_KEYS, 'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis'}
    modules = set(imported_top_levels(sources)) - set(sys.stdlib_module_names) - local
    known = declared('exec_depend') | declared('test_depend')
    missing = sorted(keys.get(m, m) for m in modules if keys.get(m, m) not in known)
    assert missing == []
