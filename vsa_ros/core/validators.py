"""
Argument checks shared by core, io and sim: one wording for one kind of bad input.

Each check returns the value converted (float, int or a float64 array) or raises naming the
argument: TypeError for the wrong kind of value (a bool or a string where a number belongs),
ValueError for a value of the right kind outside its domain (NaN, inf, a sign, a range, a
shape).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def real_number(value: Any, name: str) -> float:
    """
    Return ``value`` as a finite float.

    Accepts Python and numpy numbers (and 0-d arrays); refuses bool and strings.

    Raises
    ------
    TypeError
        Not a real number.
    ValueError
        NaN or inf.

    """
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise TypeError(f'{name} must be a real number, got {type(value).__name__}')
    try:
        number = float(value)
    except (TypeError, ValueError) as error:
        raise TypeError(f'{name} must be a real number, got {type(value).__name__}') from error
    if not math.isfinite(number):
        raise ValueError(f'{name} must be finite, got {number!r}')
    return number


def positive(value: Any, name: str, allow_zero: bool = False) -> float:
    """
    Return ``value`` as a finite float > 0 (>= 0 with ``allow_zero``).

    Raises
    ------
    TypeError
        Not a real number.
    ValueError
        NaN, inf, negative, or zero without ``allow_zero``.

    """
    number = real_number(value, name)
    if number < 0.0 or (number == 0.0 and not allow_zero):
        raise ValueError(f'{name} must be {">=" if allow_zero else ">"} 0, got {number!r}')
    return number


def in_range(value: Any, name: str, low: float, high: float) -> float:
    """
    Return ``value`` as a float in the closed interval [low, high].

    Raises
    ------
    TypeError
        Not a real number.
    ValueError
        NaN, inf or outside [low, high].

    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise TypeError(f'{name} must be a number, got {value!r}')
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f'{name} must be in [{low}, {high}], got {value}')
    return float(value)


def integer(value: Any, name: str) -> int:
    """
    Return ``value`` as an int (Python or numpy integer, not bool).

    Raises
    ------
    TypeError
        Not an integer.

    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f'{name} must be an int, got {value!r}')
    return int(value)


def finite_array(value: Any, name: str, shape: tuple[int, ...] | None = None) -> FloatArray:
    """
    Return ``value`` as a new float64 array with only finite entries (and ``shape`` if given).

    Raises
    ------
    TypeError
        Not convertible to a numeric array.
    ValueError
        Another shape than ``shape``, or NaN or inf entries.

    """
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f'{name} must be numeric') from exc
    if shape is not None and array.shape != shape:
        raise ValueError(f'{name} must have shape {shape}; got shape {array.shape}')
    if not np.all(np.isfinite(array)):
        raise ValueError(f'{name} must be finite (no NaN or inf)')
    return array
