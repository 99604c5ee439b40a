"""The layer rule of architecture.md: core imports nothing of ROS, serial, bags or other layers."""

import ast
from pathlib import Path

import vsa_ros

PACKAGE_ROOT = Path(vsa_ros.__file__).parent
FORBIDDEN_IN_CORE = ('rclpy', 'serial', 'rosbags', 'ament_', 'vsa_interfaces', 'vsa_ros.io',
                     'vsa_ros.sim', 'vsa_ros.nodes', 'vsa_ros.tools')


def imported_modules(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import: resolve against the module's package
                package = path.parent.relative_to(PACKAGE_ROOT.parent).parts
                base = '.'.join(package[:len(package) - node.level + 1])
                yield f'{base}.{node.module}' if node.module else base
            else:
                yield node.module


def is_forbidden(module):
    return (module.endswith('_msgs') or module.split('.')[0].endswith('_msgs')
            or any(module == bad or module.startswith(bad + '.') or
                   (bad.endswith('_') and module.startswith(bad)) for bad in FORBIDDEN_IN_CORE))


def test_core_imports_only_stdlib_numpy_scipy():
    core_files = sorted((PACKAGE_ROOT / 'core').rglob('*.py'))
    assert core_files, 'vsa_ros/core has no modules'
    offenders = [(path.name, module) for path in core_files for module in imported_modules(path)
                 if is_forbidden(module)]
    assert offenders == []


def test_rule_detects_forbidden_imports(tmp_path):
    # The checker itself must catch what it is meant to catch.
    assert is_forbidden('rclpy.node') and is_forbidden('sensor_msgs.msg')
    assert is_forbidden('serial') and is_forbidden('ament_index_python')
    assert is_forbidden('vsa_ros.io.transport')
    assert not is_forbidden('numpy') and not is_forbidden('scipy.optimize')
    assert not is_forbidden('vsa_ros.core.lwpr')
