"""
ROS parameters from a node's settings dataclass: declared from its fields, read back into it.

Every node's settings are a frozen dataclass whose fields carry a ``Setting``
(vsa_ros/core/parameter_spec.py).  ``declare_settings`` declares one parameter per field with a
``ParameterDescriptor`` (description with the unit, ``FloatingPointRange``/``IntegerRange`` from
the bounds, ``read_only``), with the field's default, or only its type when the setting is
required or unset; ``read_settings`` reads them back and builds the dataclass, which validates
them together and raises ``ValueError``/``TypeError`` naming the parameter.
"""

from __future__ import annotations

from typing import Any, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

from vsa_ros.core.parameter_spec import Setting, settings_of

__all__ = ['declare_and_read_settings', 'declare_settings', 'descriptor', 'float_range',
           'read_settings']

Config = TypeVar('Config')

_TYPES = {
    'bool': Parameter.Type.BOOL, 'integer': Parameter.Type.INTEGER,
    'double': Parameter.Type.DOUBLE, 'string': Parameter.Type.STRING,
    'integer_array': Parameter.Type.INTEGER_ARRAY, 'double_array': Parameter.Type.DOUBLE_ARRAY,
    'string_array': Parameter.Type.STRING_ARRAY,
}


def float_range(low: float, high: float) -> list[FloatingPointRange]:
    """Return the descriptor range [low, high] of a double parameter (no step)."""
    return [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]


def _int_range(low: int, high: int) -> list[IntegerRange]:
    return [IntegerRange(from_value=int(low), to_value=int(high), step=1)]


def descriptor(spec: Setting) -> ParameterDescriptor:
    """Return the ``ParameterDescriptor`` of one setting."""
    result = ParameterDescriptor(description=spec.ros_description(), read_only=spec.read_only)
    if spec.bounds is not None:
        if spec.kind.startswith('integer'):
            result.integer_range = _int_range(*spec.bounds)
        else:
            result.floating_point_range = float_range(*spec.bounds)
    return result


def declare_settings(node: Node, config_type: type) -> None:
    """
    Declare one ROS parameter per setting of ``config_type`` on ``node``.

    Raises
    ------
    rclpy.exceptions.ParameterException
        A parameter override of the wrong type or outside its range (rclpy's own check).

    """
    for field, spec in settings_of(config_type):
        if spec.declared_without_value:
            default: Any = _TYPES[spec.kind]
        elif isinstance(field.default, tuple):
            default = list(field.default)
        else:
            default = field.default
        node.declare_parameter(field.name, default, descriptor(spec))


def read_settings(node: Node, config_type: type[Config], **derived: Any) -> Config:
    """
    Read the declared parameters of ``config_type`` back into one (validated) instance.

    Parameters
    ----------
    node : Node
        The node whose parameters were declared by ``declare_settings``.
    config_type : dataclass type
        Its settings.
    **derived
        Values of fields that are not parameters.

    Raises
    ------
    ValueError
        A required parameter unset, or the dataclass's own refusal (naming the parameter).

    """
    values = dict(derived)
    for field, spec in settings_of(config_type):
        try:
            value = node.get_parameter(field.name).value
        except ParameterUninitializedException:
            value = None
        if value is None:
            if spec.required:
                raise ValueError(f"parameter '{field.name}' is required: {spec.required}")
            continue  # unset: the dataclass default (or what it derives) applies
        if spec.kind.endswith('_array'):
            value = tuple(value)
        values[field.name] = value
    return config_type(**values)


def declare_and_read_settings(node: Node, config_type: type[Config], **derived: Any) -> Config:
    """Declare the parameters of ``config_type`` and read them back (at construction)."""
    declare_settings(node, config_type)
    return read_settings(node, config_type, **derived)
