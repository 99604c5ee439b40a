"""Tests of the antagonistic qbmove model (method.md eq. 4-5) and its inverse."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from scipy.optimize import brentq

from vsa_ros.core.qbmove_model import (
    FIRMWARE_MAX_PRESET, MOTOR_LIMIT, QbmoveModel, solve_increasing, SpringParameters)

A, K = 6.8465, 0.0223
ASYM = QbmoveModel(SpringParameters(k=1.15 * K, a=A), SpringParameters(k=K, a=A))
ASYM_SHAPE = QbmoveModel(SpringParameters(k=0.02, a=7.5), SpringParameters(k=0.026, a=6.1))


def _direct_stiffness(s1, s2, x, q1, q2):
    # Eq. (5) written out independently of the module.
    return s1.a * s1.k * np.cosh(s1.a * (x - q1)) + s2.a * s2.k * np.cosh(s2.a * (x - q2))


def _direct_torque(s1, s2, x, q1, q2):
    return -s1.k * np.sinh(s1.a * (x - q1)) - s2.k * np.sinh(s2.a * (x - q2))


def test_defaults_are_the_article_values():
    model = QbmoveModel()
    assert model.spring1 == SpringParameters(k=0.0223, a=6.8465) == model.spring2
    assert model.symmetric
    assert math.isclose(MOTOR_LIMIT, 2.876, abs_tol=5e-4)  # qbmove-protocol.md §3.2
    assert math.isclose(FIRMWARE_MAX_PRESET, 0.575, abs_tol=5e-4)  # §3.4: 3000 wire ticks


def test_symmetric_equilibrium_is_the_mean_eq4():
    model = QbmoveModel()
    q1 = np.array([0.3, -1.0, 0.7, 2.0])
    q2 = np.array([-0.3, 0.2, 0.7, 1.0])
    np.testing.assert_allclose(model.equilibrium(q1, q2), (q1 + q2) / 2, atol=1e-14)


def test_protocol_table_of_no_load_stiffness():
    # qbmove-protocol.md §7: sigma(p) = 2ak cosh(ap) with a = 6.7328, k = 0.0222.
    spring = SpringParameters(k=0.0222, a=6.7328)
    model = QbmoveModel(spring, spring)
    ticks = np.array([0, 1000, 2000, 3000, 4000])
    preset = ticks * math.pi / 16384
    table = np.array([0.30, 0.58, 1.99, 7.2, 26.0])
    got = model.stiffness(0.0, preset, -preset)
    np.testing.assert_allclose(got, table, rtol=0.03)


def test_article_stiffness_range_is_reachable_with_the_default_limits():
    low, high = QbmoveModel().stiffness_range(0.0)
    assert math.isclose(low, 2 * A * K, rel_tol=1e-12)
    assert low < 0.5 and high >= 13.0  # method.md: 0.5 to 13 N*m/rad
    # The firmware's default calibrated preset only reaches about 7.8 N*m/rad.
    low_fw, high_fw = QbmoveModel(max_preset=FIRMWARE_MAX_PRESET).stiffness_range(0.0)
    assert math.isclose(high_fw, 2 * A * K * math.cosh(A * FIRMWARE_MAX_PRESET), rel_tol=1e-9)
    assert 7.0 < high_fw < 8.5


def test_symmetric_inverse_closed_form():
    model = QbmoveModel()
    x = np.array([-1.0, 0.0, 0.4])
    s = np.array([0.5, 5.0, 13.0])
    p = np.arccosh(s / (2 * A * K)) / A
    result = model.inverse(x, s)
    np.testing.assert_allclose(result.q1, x + p, atol=1e-12)
    np.testing.assert_allclose(result.q2, x - p, atol=1e-12)
    assert not np.any(result.clamped)
    assert result.success
    q1, q2 = result
    np.testing.assert_array_equal(q1, result.q1)


@pytest.mark.parametrize('model', [ASYM, ASYM_SHAPE])
def test_asymmetric_equilibrium_against_brentq(model):
    s1, s2 = model.spring1, model.spring2
    q1 = np.array([0.5, -0.2, 1.3, 0.0, -2.0])
    q2 = np.array([-0.4, -0.9, 1.0, 0.0, -1.5])
    tau = np.array([0.0, 0.3, -0.5, 1.0, -0.05])
    got = model.equilibrium(q1, q2, tau)
    for i in range(len(q1)):
        expected = brentq(lambda x: _direct_torque(s1, s2, x, q1[i], q2[i]) + tau[i],
                          -5.0, 5.0, xtol=1e-14)
        assert got[i] == pytest.approx(expected, abs=1e-10)


def test_asymmetric_equilibrium_moves_towards_the_stiffer_spring():
    # The 15 % stiffer spring 1 pulls the unloaded shaft towards motor 1.
    x = ASYM.equilibrium(0.4, -0.4)
    assert 0.0 < x < 0.4


@pytest.mark.parametrize('model', [ASYM, ASYM_SHAPE])
def test_asymmetric_inverse_solves_both_equations(model):
    s1, s2 = model.spring1, model.spring2
    x = np.linspace(-1.5, 1.5, 13)
    s_low, s_high = model.stiffness_range(x)
    s = np.linspace(0.6, 12.0, 13)
    assert np.all(s > s_low) and np.all(s < s_high)
    result = model.inverse(x, s)
    assert result.success and not np.any(result.clamped)
    np.testing.assert_allclose(_direct_torque(s1, s2, x, result.q1, result.q2), 0.0, atol=1e-10)
    np.testing.assert_allclose(_direct_stiffness(s1, s2, x, result.q1, result.q2), s,
                               rtol=1e-10)
    assert np.all(result.q1 >= x) and np.all(result.q2 <= x)  # ROS sign convention, §3.4


def test_inverse_clamps_and_reports():
    model = QbmoveModel()
    result = model.inverse([0.0, 0.0, 4.0, 2.5], [0.1, 50.0, 1.0, 13.0])
    np.testing.assert_array_equal(result.position_clamped, [False, False, True, False])
    np.testing.assert_array_equal(result.stiffness_clamped, [True, True, True, True])
    assert result.stiffness[0] == pytest.approx(2 * A * K)
    assert result.stiffness[1] == pytest.approx(2 * A * K * math.cosh(A * 0.65))
    assert result.position[2] == pytest.approx(MOTOR_LIMIT)
    # At 2.5 rad the motor-1 limit binds: q1 = MOTOR_LIMIT.
    assert result.q1[3] == pytest.approx(MOTOR_LIMIT)
    assert result.stiffness[3] == pytest.approx(2 * A * K * math.cosh(A * (MOTOR_LIMIT - 2.5)))
    assert np.all(result.q1 <= MOTOR_LIMIT + 1e-12) and np.all(result.q2 >= -MOTOR_LIMIT - 1e-12)
    assert 'clamped' in result.message


def test_asymmetric_limits_bind():
    model = ASYM
    result = model.inverse(0.0, 100.0)
    assert result.stiffness_clamped
    preset = (result.q1 - result.q2) / 2
    assert preset == pytest.approx(model.max_preset, abs=1e-9)
    deflection_model = QbmoveModel(ASYM.spring1, ASYM.spring2, max_preset=2.0,
                                   max_deflection=0.5)
    result = deflection_model.inverse(0.0, 100.0)
    # The softer spring 2 deflects more and reaches the deflection limit first.
    assert -result.q2 == pytest.approx(0.5, abs=1e-9)
    assert result.q1 < 0.5


def test_scalar_in_scalar_out_and_shapes():
    model = ASYM
    assert np.ndim(model.equilibrium(0.1, -0.1)) == 0
    assert np.ndim(model.inverse(0.1, 3.0).q1) == 0
    grid = model.inverse(np.zeros((3, 4)), 3.0)
    assert grid.q1.shape == (3, 4) and grid.clamped.shape == (3, 4)


@pytest.mark.parametrize('bad', [float('nan'), float('inf')])
def test_nan_is_refused_naming_the_argument(bad):
    model = QbmoveModel()
    with pytest.raises(ValueError, match='stiffness'):
        model.inverse(0.0, bad)
    with pytest.raises(ValueError, match='position'):
        model.inverse([0.0, bad], 3.0)
    with pytest.raises(ValueError, match='q2'):
        model.equilibrium(0.0, bad)
    with pytest.raises(ValueError, match='tau_ext'):
        ASYM.equilibrium(0.0, 0.0, bad)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match='k'):
        SpringParameters(k=-1.0)
    with pytest.raises(ValueError, match='a'):
        SpringParameters(a=float('nan'))
    with pytest.raises(TypeError, match='spring1'):
        QbmoveModel(spring1=(0.02, 6.8))
    with pytest.raises(ValueError, match='max_preset'):
        QbmoveModel(max_preset=0.0)
    with pytest.raises(ValueError, match='motor_limits'):
        QbmoveModel(motor_limits=(1.0, -1.0))


@settings(max_examples=60, deadline=None)
@given(k1=st.floats(0.01, 0.04), k2=st.floats(0.01, 0.04), a1=st.floats(4.0, 9.0),
       a2=st.floats(4.0, 9.0), x=st.floats(-2.0, 2.0), fraction=st.floats(0.0, 1.0))
def test_round_trip_property(k1, k2, a1, a2, x, fraction):
    model = QbmoveModel(SpringParameters(k1, a1), SpringParameters(k2, a2))
    low, high = model.stiffness_range(x)
    s = low + fraction * (high - low)
    result = model.inverse(x, s)
    assert result.success
    assert model.equilibrium(result.q1, result.q2) == pytest.approx(x, abs=1e-9)
    assert _direct_stiffness(model.spring1, model.spring2, x, result.q1, result.q2) == \
        pytest.approx(s, rel=1e-9)
    assert not result.clamped


def test_one_element_solve_is_that_element_of_a_vector_solve():
    # solve_increasing runs one element on floats (the controller's case) and vectors on
    # arrays: both must give the same bits, converged flags and shapes.
    def func(z):
        return np.sinh(3.0 * z) - offsets * np.cosh(z), 3.0 * np.cosh(3.0 * z) + 0 * z

    offsets = np.array([-2.0, -0.3, 0.0, 0.7, 5.0, 40.0])
    low, high = np.full(6, -2.0), np.full(6, 2.0)
    root, ok = solve_increasing(func, low, high, start=np.full(6, 0.1))
    all_offsets = offsets
    for i in range(6):
        offsets = all_offsets[i:i + 1]
        one, one_ok = solve_increasing(func, low[:1], high[:1], start=np.full(1, 0.1))
        assert one.shape == (1,) and one_ok.shape == (1,)
        assert one[0] == root[i] and one_ok[0] == ok[i]
    assert ok[:5].all()


def test_cached_results_follow_parameter_changes():
    # The inverse keeps recent results and the preset bound per set of parameters: changing
    # any public attribute must give what a new model with those parameters gives.
    base = {'spring1': SpringParameters(k=1.15 * K, a=A),
            'spring2': SpringParameters(k=K, a=A),
            'max_preset': 0.65, 'max_deflection': 0.8, 'motor_limits': (-MOTOR_LIMIT, MOTOR_LIMIT)}
    changes = {'spring1': SpringParameters(k=1.3 * K, a=A),
               'spring2': SpringParameters(k=0.9 * K, a=A),
               'max_preset': 0.5, 'max_deflection': 0.6, 'motor_limits': (-1.0, 1.0)}
    requests = ((0.4, 6.0), (0.4, 30.0), (-1.2, 3.0), (0.9, 12.0))
    for name, value in changes.items():
        model = QbmoveModel(**base)
        before = [model.inverse(*r) for r in requests]
        assert [model.inverse(*r) for r in requests] == before
        setattr(model, name, value)
        fresh = QbmoveModel(**dict(base, **{name: value}))
        for request in requests:
            got, want = model.inverse(*request), fresh.inverse(*request)
            assert (got.q1, got.q2, got.stiffness) == (want.q1, want.q2, want.stiffness), name
        assert model.stiffness_range(0.4)[1] == fresh.stiffness_range(0.4)[1], name
    # A zero's sign is not lost to a cached request of the other zero.
    model.inverse(0.0, 6.0)
    assert math.copysign(1.0, model.inverse(-0.0, 6.0).position) == -1.0
