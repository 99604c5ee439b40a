"""
The launch files name only what exists: executables, files, launch arguments and parameters.

`launch` and `launch_ros` are not installable from PyPI, so the files cannot be run here; they are
kept declarative and read with `ast`. Each node they start is built in-process with the parameter
file and the literal parameters the launch file gives, so a misspelt or wrongly typed parameter
fails here as it would at `ros2 launch`.

"""

import ast
import importlib
import inspect
from pathlib import Path
import xml.etree.ElementTree as ET

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

REPO = Path(__file__).resolve().parents[2]
LAUNCH_FILES = sorted((REPO / 'launch').glob('*.launch.py'))


def console_scripts():
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    entries = [ast.literal_eval(item) for item in value.elts]
                    pairs = (entry.split('=') for entry in entries)
                    return {name.strip(): target.strip() for name, target in pairs}
    raise AssertionError('setup.py has no console_scripts')


def calls(tree, name):
    return [node for node in ast.walk(tree) if isinstance(node, ast.Call)
            and getattr(node.func, 'id', getattr(node.func, 'attr', None)) == name]


def keyword(call, name):
    return next((kw.value for kw in call.keywords if kw.arg == name), None)


def share_paths(tree):
    """Yield ('config', 'x.yaml') for every PathJoinSubstitution([share, folder, file])."""
    for call in calls(tree, 'PathJoinSubstitution'):
        parts = call.args[0].elts
        literals = [p.value for p in parts if isinstance(p, ast.Constant)]
        if len(literals) == 2:
            yield tuple(literals)


def foreign_nodes(tree):
    """Yield (package, executable) of every Node() of another package (rviz2, ...)."""
    for call in calls(tree, 'Node'):
        package = ast.literal_eval(keyword(call, 'package'))
        if package != 'vsa_ros':
            yield package, ast.literal_eval(keyword(call, 'executable'))


def started_nodes(tree):
    """Yield (executable, parameter files, literal parameters, parameter names) per Node()."""
    for call in calls(tree, 'Node'):
        if ast.literal_eval(keyword(call, 'package')) != 'vsa_ros':
            continue  # foreign_nodes
        executable = ast.literal_eval(keyword(call, 'executable'))
        files, literals, names = [], {}, set()
        parameters = keyword(call, 'parameters')
        for item in parameters.elts if parameters is not None else []:
            if isinstance(item, ast.Dict):
                for key, value in zip(item.keys, item.values):
                    names.add(key.value)
                    try:
                        literals[key.value] = ast.literal_eval(value)
                    except ValueError:  # a LaunchConfiguration: only the name can be checked
                        pass
            else:
                files.extend(f for folder, f in share_paths(ast.Module([ast.Expr(item)], []))
                             if folder == 'config')
        yield executable, files, literals, names


def node_class(entry_point):
    module = importlib.import_module(entry_point.split(':')[0])
    classes = [c for _, c in inspect.getmembers(module, inspect.isclass)
               if issubclass(c, Node) and c.__module__ == module.__name__]
    assert len(classes) == 1, f'{module.__name__} should define one node class'
    return classes[0]


def test_there_are_launch_files_for_simulation_and_hardware():
    names = {path.name for path in LAUNCH_FILES}
    assert {'vsa_sim.launch.py', 'vsa_hardware.launch.py'} <= names


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_named_files_and_executables_exist(path):
    tree = ast.parse(path.read_text())
    scripts = console_scripts()
    for executable, _, _, _ in started_nodes(tree):
        assert executable in scripts, f'{path.name}: no executable {executable}'
    for folder, name in share_paths(tree):
        assert (REPO / folder / name).is_file(), f'{path.name}: {folder}/{name} does not exist'


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_included_launch_arguments_are_declared(path):
    tree = ast.parse(path.read_text())
    for include in calls(tree, 'IncludeLaunchDescription'):
        source = include.args[0]
        included = [f for folder, f in share_paths(ast.Module([ast.Expr(source)], []))
                    if folder == 'launch']
        assert len(included) == 1
        included_tree = ast.parse((REPO / 'launch' / included[0]).read_text())
        declared = {ast.literal_eval(c.args[0])
                    for c in calls(included_tree, 'DeclareLaunchArgument')}
        given = keyword(include, 'launch_arguments').func.value  # {...}.items()
        for key in given.keys:
            assert key.value in declared, f'{path.name} passes {key.value} to {included[0]}'


def section_applies(key, node_name, namespace):
    """Whether a parameter file's top-level key applies to a node (rcl's wildcard rules)."""
    full = f'{namespace.rstrip("/")}/{node_name}'
    return key in ('/**', f'/**/{node_name}', full) or (namespace == '/' and key == node_name)


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_other_packages_started_are_exec_depends(path):
    depends = {e.text for e in ET.parse(REPO / 'package.xml').getroot().iter('exec_depend')}
    for package, _ in foreign_nodes(ast.parse(path.read_text())):
        assert package in depends, f'{path.name} starts {package}, not in package.xml'


def test_the_launch_files_start_robot_state_publisher_and_optionally_rviz():
    for name in ('vsa_sim.launch.py', 'vsa_hardware.launch.py'):
        text = (REPO / 'launch' / name).read_text()
        assert "package='robot_state_publisher'" in text
        assert "IfCondition(LaunchConfiguration('rviz'))" in text
        assert ('config', 'vsa_arm.rviz') in set(share_paths(ast.parse(text)))


def node_parameters_from(yaml_file, node_name, namespace='/'):
    document = yaml.safe_load((REPO / 'config' / yaml_file).read_text())
    values = {}
    for key, section in document.items():
        if section_applies(key, node_name, namespace):
            values.update(section['ros__parameters'])
    assert values, f'{yaml_file} has no section for {namespace} {node_name}'
    return values


@pytest.mark.parametrize('yaml_file', sorted(p.name for p in (REPO / 'config').glob('*.yaml')))
def test_parameter_files_apply_under_any_node_name_and_namespace(yaml_file):
    # A file keyed by the bare node name is silently ignored under -r __ns:= or -r __node:=.
    node = yaml_file.split('.')[0]
    shipped = node_parameters_from(yaml_file, node)
    for name, namespace in ((node, '/arm'), ('renamed', '/'), ('renamed', '/arm/left')):
        assert node_parameters_from(yaml_file, name, namespace) == shipped


def test_the_second_driver_of_the_hardware_launch_reads_the_driver_file():
    tree = ast.parse((REPO / 'launch' / 'vsa_hardware.launch.py').read_text())
    names = [ast.literal_eval(value) for include in calls(tree, 'IncludeLaunchDescription')
             for key, value in zip(keyword(include, 'launch_arguments').func.value.keys,
                                   keyword(include, 'launch_arguments').func.value.values)
             if key.value == 'driver_name']
    assert names == ['qbmove_driver', 'qbmove_driver_2']
    for name in names:
        assert node_parameters_from('qbmove_driver.param.yaml', name)['rate'] == 100.0


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_every_parameter_is_declared_and_accepted(path, tmp_path):
    tree = ast.parse(path.read_text())
    scripts = console_scripts()
    for executable, files, literals, names in started_nodes(tree):
        cls = node_class(scripts[executable])
        values = {}
        for yaml_file in files:
            values.update(node_parameters_from(yaml_file, executable))
        values.update(literals)
        if executable == 'vsa_sim':  # keep the simulator's ports out of shared folders
            values['link_dir'] = str(tmp_path / 'ports')
        context = Context()
        rclpy.init(context=context)
        node = None
        try:
            node = cls(context=context, parameter_overrides=[
                Parameter(name, value=value) for name, value in values.items()])
            for name in set(values) | names:
                assert node.has_parameter(name), f'{path.name}: {executable} has no {name}'
        finally:
            if node is not None:
                node.destroy_node()
            context.try_shutdown()
