"""The shared argument checks (core/validators.py): what they accept, and the error they name."""

import math

import numpy as np
import pytest

from vsa_ros.core.validators import finite_array, in_range, integer, positive, real_number


def test_real_number_accepts_python_and_numpy_numbers():
    assert real_number(2, 'x') == 2.0 and isinstance(real_number(2, 'x'), float)
    assert real_number(np.float32(0.5), 'x') == 0.5
    assert real_number(np.array(1.5), 'x') == 1.5


@pytest.mark.parametrize('value, error, message', [
    (True, TypeError, 'x must be a real number, got bool'),
    ('1.0', TypeError, 'x must be a real number, got str'),
    (None, TypeError, 'x must be a real number, got NoneType'),
    (math.nan, ValueError, 'x must be finite, got nan'),
    (-math.inf, ValueError, 'x must be finite, got -inf'),
])
def test_real_number_refuses_by_name(value, error, message):
    with pytest.raises(error) as info:
        real_number(value, 'x')
    assert str(info.value) == message


def test_positive_with_and_without_zero():
    assert positive(3, 'gain') == 3.0
    assert positive(0.0, 'gain', allow_zero=True) == 0.0
    with pytest.raises(ValueError, match=r'^gain must be > 0, got 0.0$'):
        positive(0.0, 'gain')
    with pytest.raises(ValueError, match=r'^gain must be >= 0, got -1.0$'):
        positive(-1, 'gain', allow_zero=True)
    with pytest.raises(ValueError, match='gain must be finite'):
        positive(math.inf, 'gain')


def test_in_range_and_integer():
    assert in_range(5, 'rate', 1.0, 10.0) == 5.0
    with pytest.raises(ValueError, match=r'^rate must be in \[1.0, 10.0\], got 11$'):
        in_range(11, 'rate', 1.0, 10.0)
    with pytest.raises(TypeError, match='rate must be a number'):
        in_range(True, 'rate', 0.0, 10.0)
    assert integer(np.int64(4), 'count') == 4
    with pytest.raises(TypeError, match='count must be an int, got 4.0'):
        integer(4.0, 'count')
    with pytest.raises(TypeError, match='count must be an int, got False'):
        integer(False, 'count')


def test_finite_array_copies_and_checks_shape_and_values():
    source = np.array([1.0, 2.0])
    array = finite_array(source, 'centre', (2,))
    array[0] = 9.0
    assert source[0] == 1.0
    with pytest.raises(ValueError, match=r'centre must have shape \(2,\); got shape \(3,\)'):
        finite_array([1, 2, 3], 'centre', (2,))
    with pytest.raises(ValueError, match=r'centre must be finite \(no NaN or inf\)'):
        finite_array([1, math.nan], 'centre')
    with pytest.raises(TypeError, match='centre must be numeric'):
        finite_array(['a', 'b'], 'centre')
