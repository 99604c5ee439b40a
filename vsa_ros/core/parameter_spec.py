"""
One declaration per node setting: description, unit, bounds and read-only, beside its default.

A node's settings are a frozen dataclass whose fields are made with ``setting(...)``.  Each field's
metadata (a ``Setting``) is the one source of the ROS parameter's descriptor
(vsa_ros/nodes/parameters.py), of the README's parameter tables and of the check of the shipped
parameter files (scripts/param_tables.py).  ``check_settings`` validates the scalar fields
against it once, in the dataclass's ``__post_init__``; arrays and rules that tie fields together
are the dataclass's own checks.  Nothing here imports ROS.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Iterator

__all__ = ['check_settings', 'KINDS', 'Setting', 'setting', 'settings_of']

#: Parameter kinds, as ROS parameter types (``double_array`` is PARAMETER_DOUBLE_ARRAY).
KINDS = ('bool', 'integer', 'double', 'string', 'integer_array', 'double_array',
         'string_array')
_SCALAR_KINDS = {bool: 'bool', int: 'integer', float: 'double', str: 'string'}


@dataclasses.dataclass(frozen=True)
class Setting:
    """
    What a node setting is, for its ROS parameter and its documentation.

    Attributes
    ----------
    description : str
        What the setting does, without its unit.
    kind : str
        One of ``KINDS``.
    unit : str
        SI unit (``'s'``, ``'Hz'``, ``'rad'``, ``'N*m/rad'``); empty when dimensionless.
    bounds : (float, float) or None
        Inclusive (low, high): the parameter's ROS range, and for a scalar also checked by
        ``check_settings``.  For an array the range applies to each element.
    read_only : bool
        The parameter cannot change after start (False: the node reads the live value).
    unset : bool
        Declared without a value (a typed ROS parameter that reads as unset); the dataclass
        default, or a value the dataclass derives from other fields, applies.
    required : str
        Non-empty for a setting without a default: what to give (the node refuses to start
        without it and says this).

    """

    description: str
    kind: str
    unit: str = ''
    bounds: tuple[float, float] | None = None
    read_only: bool = True
    unset: bool = False
    required: str = ''

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f'kind must be one of {KINDS}, got {self.kind!r}')
        if self.bounds is not None and not self.bounds[0] <= self.bounds[1]:
            raise ValueError(f'bounds must be (low, high) with low <= high, got {self.bounds}')

    @property
    def declared_without_value(self) -> bool:
        """Whether the ROS parameter is declared with its type only (required or unset)."""
        return bool(self.required) or self.unset

    def ros_description(self) -> str:
        """Return the descriptor's description: the text with the unit in brackets at its end."""
        if not self.unit:
            return self.description
        text = self.description
        stop = '.' if text.endswith('.') else ''
        return f'{text[:len(text) - len(stop)]} [{self.unit}]{stop}'


def setting(default: Any = dataclasses.MISSING, description: str = '', *, kind: str | None = None,
            unit: str = '', bounds: tuple[float, float] | None = None, read_only: bool = True,
            unset: bool = False, required: str = '') -> Any:
    """
    Return a dataclass field carrying a ``Setting`` in its metadata (key ``'setting'``).

    Parameters
    ----------
    default : object, optional
        The default (a tuple for an array). Omitted for a required setting.
    description, unit, bounds, read_only, unset, required
        As ``Setting``.
    kind : str, optional
        One of ``KINDS``; inferred from ``default`` when omitted (a non-empty tuple from its
        first element).

    """
    if kind is None:
        kind = _kind_of(default)
    spec = Setting(description=description, kind=kind, unit=unit, bounds=bounds,
                   read_only=read_only, unset=unset, required=required)
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata={'setting': spec})
    return dataclasses.field(default=default, metadata={'setting': spec})


def _kind_of(default: Any) -> str:
    if isinstance(default, tuple) and default:
        element = _SCALAR_KINDS.get(type(default[0]))
        if element is not None and element != 'bool':
            return f'{element}_array'
    elif type(default) in _SCALAR_KINDS:
        return _SCALAR_KINDS[type(default)]
    raise ValueError(f'give kind= for a setting with default {default!r}')


def settings_of(config_type: type) -> Iterator[tuple[dataclasses.Field, Setting]]:
    """
    Yield (field, setting) for every field of ``config_type`` made with ``setting``.

    Parameters
    ----------
    config_type : dataclass type
        A settings dataclass.

    """
    for field in dataclasses.fields(config_type):
        spec = field.metadata.get('setting')
        if spec is not None:
            yield field, spec


def check_settings(config: Any) -> None:
    """
    Check every scalar setting of ``config`` against its kind and bounds.

    Raises
    ------
    TypeError
        A value of the wrong type, naming the setting.
    ValueError
        A value outside its bounds (or a double that is not finite), naming the setting.

    """
    for field, spec in settings_of(type(config)):
        name, value = field.name, getattr(config, field.name)
        if spec.kind == 'bool':
            if not isinstance(value, bool):
                raise TypeError(f'{name} must be a bool, got {value!r}')
        elif spec.kind == 'integer':
            if isinstance(value, bool) or not isinstance(value, int):
                raise TypeError(f'{name} must be an int, got {value!r}')
            if spec.bounds is not None and not spec.bounds[0] <= value <= spec.bounds[1]:
                raise ValueError(f'{name} must be in {int(spec.bounds[0])}..'
                                 f'{int(spec.bounds[1])}, got {value}')
        elif spec.kind == 'double':
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise TypeError(f'{name} must be a number, got {value!r}')
            if spec.bounds is not None and not (
                    math.isfinite(value) and spec.bounds[0] <= value <= spec.bounds[1]):
                raise ValueError(f'{name} must be in [{spec.bounds[0]}, {spec.bounds[1]}], '
                                 f'got {value}')
        elif spec.kind == 'string':
            if not isinstance(value, str):
                raise TypeError(f'{name} must be a str, got {value!r}')
