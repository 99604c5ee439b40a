"""package.xml declares every package the code imports (rosdep installs what it lists)."""

import ast
import configparser
from pathlib import Path
import re
import sys
import xml.etree.ElementTree as ET

REPO = Path(__file__).resolve().parents[2]
#: Python modules that are not ROS packages -> their rosdep keys.
PYTHON_KEYS = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'serial': 'python3-serial',
               'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm',
               'yaml': 'python3-yaml', 'rosbags': 'python3-rosbags-pip',
               'numba': 'python3-numba'}
#: pytest plugins, by the ini option or marker that needs them -> their rosdep keys.
PLUGIN_KEYS = {'timeout': 'python3-pytest-timeout'}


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


def test_the_pytest_plugins_the_suite_needs_are_test_depends():
    # A plugin is not imported, so the check above misses it: without pytest-timeout, pytest.ini's
    # `timeout` is an unknown option and, with --strict-markers, every file using
    # @pytest.mark.timeout fails at collection (issue 16, on apt ROS).
    ini = configparser.ConfigParser()
    ini.read(REPO / 'pytest.ini')
    used = set(ini['pytest']) | {marker for path in (REPO / 'test').rglob('*.py')
                                 for marker in re.findall(r'pytest\.mark\.(\w+)',
                                                          path.read_text())}
    needed = {PLUGIN_KEYS[name] for name in used if name in PLUGIN_KEYS}
    assert needed == {'python3-pytest-timeout'}
    assert needed <= declared('test_depend') | declared('exec_depend')
