"""
Print the README's parameter tables from the nodes' settings dataclasses (their one source).

Each node's parameters are the fields of one frozen dataclass with a ``Setting`` each
(vsa_ros/core/parameter_spec.py): name, default, unit, range, read-only and description come
from there, and the shipped value from ``config/<node>.param.yaml`` where it differs.
``check_parameter_file(node)`` lists what in that file the node would refuse (unknown names,
wrong types, values outside a range); test/system/test_readme.py runs both.  Run with
``--readme`` to rewrite the README's tables in place, or with node names to print theirs.
"""

import importlib
from pathlib import Path
import sys

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from vsa_ros.core.parameter_spec import settings_of  # noqa: E402

#: node -> 'module:settings class'
NODES = {
    'qbmove_driver': 'vsa_ros.io.driver_config:DriverConfig',
    'lwpr_controller': 'vsa_ros.nodes.lwpr_controller_node:LwprControllerConfig',
    'stiffness_shaper': 'vsa_ros.nodes.stiffness_shaper_node:StiffnessShaperConfig',
    'stiffness_estimator': 'vsa_ros.nodes.stiffness_estimator_node:StiffnessEstimatorConfig',
    'vsa_sim': 'vsa_ros.nodes.vsa_sim_node:VsaSimConfig',
}
# YAML value types ROS accepts for each kind (an int is refused for a double parameter).
_ELEMENT_TYPES = {'bool': bool, 'integer': int, 'double': float, 'string': str}


def settings_class(node: str) -> type:
    """Return the settings dataclass of ``node``."""
    module, name = NODES[node].split(':')
    return getattr(importlib.import_module(module), name)


def shipped_values(node: str, path: Path | None = None) -> dict:
    """Return the parameters set in ``config/<node>.param.yaml`` (every section merged)."""
    path = REPO / 'config' / f'{node}.param.yaml' if path is None else path
    document = yaml.safe_load(Path(path).read_text())
    values = {}
    for section in document.values():
        values.update(section.get('ros__parameters') or {})
    return values


def _text(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (tuple, list)):
        return '[' + ', '.join(_text(v) for v in value) + ']'
    if value == '':
        return "''"
    return str(value)


def table(node: str) -> str:
    """Return the README table of ``node``'s parameters (Markdown)."""
    config_type = settings_class(node)
    shipped = shipped_values(node)
    lines = [f'Parameters (`{config_type.__name__}`; the shipped file '
             f'`config/{node}.param.yaml` sets the values in its column):', '',
             '| parameter | default | shipped | unit | range | meaning |',
             '|---|---|---|---|---|---|']
    for field, spec in settings_of(config_type):
        if spec.required:
            default = 'required'
        elif spec.unset:
            default = '(unset)'
        else:
            default = f'`{_text(field.default)}`'
        value = shipped.get(field.name)
        file_value = '' if value is None or (
            not spec.declared_without_value and list(_as_tuple(value)) ==
            list(_as_tuple(field.default))) else f'`{_text(value)}`'
        bounds = '' if spec.bounds is None else ' .. '.join(
            str(v) if isinstance(v, int) else f'{v:g}' for v in spec.bounds)
        meaning = spec.description + ('' if spec.read_only else ' Can change at run time.')
        lines.append(f'| `{field.name}` | {default} | {file_value} | {spec.unit} | {bounds} | '
                     f'{meaning.replace("|", "/")} |')
    return '\n'.join(lines)


def _as_tuple(value) -> tuple:
    return tuple(value) if isinstance(value, (tuple, list)) else (value,)


def check_parameter_file(node: str, path: Path | None = None) -> list[str]:
    """Return what the node would refuse in its parameter file (default: the shipped one)."""
    specs = {field.name: spec for field, spec in settings_of(settings_class(node))}
    problems = []
    for name, value in shipped_values(node, path).items():
        spec = specs.get(name)
        if spec is None:
            problems.append(f'{name}: not a parameter of {node}')
            continue
        array = spec.kind.endswith('_array')
        element_type = _ELEMENT_TYPES[spec.kind.removesuffix('_array')]
        if array != isinstance(value, list):
            problems.append(f'{name}: {value!r} is not a {spec.kind}')
            continue
        for element in _as_tuple(value):
            if type(element) is not element_type:
                problems.append(f'{name}: {element!r} is not a {spec.kind}')
            elif spec.bounds is not None and not spec.bounds[0] <= element <= spec.bounds[1]:
                problems.append(f'{name}: {element!r} outside [{spec.bounds[0]}, '
                                f'{spec.bounds[1]}]')
    return problems


def update_readme(path: Path = REPO / 'README.md') -> None:
    """Replace every node's table in the README by the current one."""
    text = Path(path).read_text()
    for node in NODES:
        start = text.index(table(node).split('\n')[0].split(';')[0])
        end = text.index('\n\n', text.index('\n|---', start) + 1)
        text = text[:start] + table(node) + text[end:]
    Path(path).write_text(text)


if __name__ == '__main__':
    if sys.argv[1:] == ['--readme']:
        update_readme()
    else:
        for name in sys.argv[1:] or NODES:
            print(table(name), end='\n\n')
