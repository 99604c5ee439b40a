"""
The layer rules of architecture.md (core <- io <- sim, nodes, tools), checked on the imports.

- core imports nothing of ROS, serial, bags or the package's other layers;
- rclpy and ROS message/service packages only in nodes/ and tools/;
- io imports neither sim, nodes nor tools;
- sim imports neither nodes nor tools.
"""

import ast
from pathlib import Path

import vsa_ros

PACKAGE_ROOT = Path(vsa_ros.__file__).parent
#: Top-level names of ROS client and interface packages (besides every *_msgs, *_srvs and
#: *_interfaces package, which is_ros catches by suffix).
ROS_PACKAGES = ('rclpy', 'launch', 'launch_ros', 'rosidl_runtime_py')
FORBIDDEN_IN_CORE = ('rclpy', 'serial', 'rosbags', 'ament_', 'vsa_interfaces', 'vsa_ros.io',
                     'vsa_ros.sim', 'vsa_ros.nodes', 'vsa_ros.tools')
FORBIDDEN_IN_LAYER = {
    'io': ('vsa_ros.sim', 'vsa_ros.nodes', 'vsa_ros.tools'),
    'sim': ('vsa_ros.nodes', 'vsa_ros.tools'),
}
#: Layers where rclpy and message packages belong.
ROS_LAYERS = ('nodes', 'tools')
#: Files allowed to break a rule, each with its reason (none: vsa_sim's node moved to nodes/).
KNOWN_EXCEPTIONS: set[str] = set()


def imported_modules(path, root=PACKAGE_ROOT.parent):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import: resolve against the module's package
                package = path.parent.relative_to(root).parts
                base = '.'.join(package[:len(package) - node.level + 1])
                yield f'{base}.{node.module}' if node.module else base
            else:
                yield node.module


def within(module, prefixes):
    return any(module == bad or module.startswith(bad + '.') or
               (bad.endswith('_') and module.startswith(bad)) for bad in prefixes)


def is_ros(module):
    top = module.split('.')[0]
    return (top.endswith(('_msgs', '_srvs', '_interfaces')) or top.startswith('ament_')
            or top in ROS_PACKAGES)


def is_forbidden(module):
    """Return whether core may not import ``module``."""
    return is_ros(module) or within(module, FORBIDDEN_IN_CORE)


def layer_files(layer):
    files = sorted((PACKAGE_ROOT / layer).rglob('*.py'))
    assert files, f'vsa_ros/{layer} has no modules'
    return [path for path in files
            if path.relative_to(PACKAGE_ROOT).as_posix() not in KNOWN_EXCEPTIONS]


def offenders(layer, rule):
    return [(path.relative_to(PACKAGE_ROOT).as_posix(), module) for path in layer_files(layer)
            for module in imported_modules(path) if rule(module)]


def test_core_imports_only_stdlib_numpy_scipy():
    assert offenders('core', is_forbidden) == []


def test_ros_packages_only_in_nodes_and_tools():
    layers = [p.name for p in PACKAGE_ROOT.iterdir() if p.is_dir() and p.name != '__pycache__']
    assert set(ROS_LAYERS) <= set(layers)
    found = [item for layer in layers if layer not in ROS_LAYERS
             for item in offenders(layer, is_ros)]
    assert found == []
    top_level = [(path.name, module) for path in sorted(PACKAGE_ROOT.glob('*.py'))
                 for module in imported_modules(path) if is_ros(module)]
    assert top_level == []


def test_io_imports_neither_sim_nodes_nor_tools():
    assert offenders('io', lambda module: within(module, FORBIDDEN_IN_LAYER['io'])) == []


def test_sim_imports_neither_nodes_nor_tools():
    assert offenders('sim', lambda module: within(module, FORBIDDEN_IN_LAYER['sim'])) == []


def test_known_exceptions_still_exist():
    # An exception for a file that has moved away would silently widen the rule.
    missing = [name for name in KNOWN_EXCEPTIONS if not (PACKAGE_ROOT / name).exists()]
    assert missing == [], f'drop {missing} from KNOWN_EXCEPTIONS'


def test_rules_detect_forbidden_imports(tmp_path):
    # The checkers themselves must catch what they are meant to catch.
    assert is_forbidden('rclpy.node') and is_forbidden('sensor_msgs.msg')
    assert is_forbidden('serial') and is_forbidden('ament_index_python')
    assert is_forbidden('vsa_ros.io.transport')
    assert not is_forbidden('numpy') and not is_forbidden('scipy.optimize')
    assert not is_forbidden('vsa_ros.core.lwpr')
    for ros in ('rclpy', 'std_srvs.srv', 'rcl_interfaces.msg', 'builtin_interfaces.msg',
                'vsa_interfaces.srv', 'lifecycle_msgs.msg', 'launch_ros.actions'):
        assert is_ros(ros), ros
    assert not is_ros('numpy') and not is_ros('vsa_ros.core.names') and not is_ros('serial')
    assert within('vsa_ros.sim.arm', FORBIDDEN_IN_LAYER['io'])
    assert within('vsa_ros.nodes', FORBIDDEN_IN_LAYER['sim'])
    assert not within('vsa_ros.simulation', FORBIDDEN_IN_LAYER['io'])
    assert not within('vsa_ros.io.bags', FORBIDDEN_IN_LAYER['sim'])
    # Relative imports resolve against the module's package.
    module = tmp_path / 'vsa_ros' / 'sim' / 'probe.py'
    module.parent.mkdir(parents=True)
    module.write_text('from ..nodes import runner\nfrom . import arm\n')
    assert list(imported_modules(module, tmp_path)) == ['vsa_ros.nodes', 'vsa_ros.sim']
