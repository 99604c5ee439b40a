"""Joint references along a trajectory and qbrobotics' stiffness preset (core/trajectory.py)."""

import math

import numpy as np
import pytest

from vsa_ros.core.qbmove_model import QbmoveModel
from vsa_ros.core.trajectory import preset_stiffness, ReferenceTrajectory

A, K = 6.8465, 0.0223  # nominal springs


def test_references_move_linearly_between_points_and_hold_the_last():
    nan = math.nan
    trajectory = ReferenceTrajectory([0.0, 1.0, 3.0],
                                     [[0.0, nan], [0.5, nan], [-0.5, nan]],
                                     [[2.0, nan], [4.0, nan], [4.0, nan]])
    assert trajectory.duration == 3.0
    positions, stiffnesses = trajectory.sample(0.5)
    assert positions[0] == pytest.approx(0.25) and stiffnesses[0] == pytest.approx(3.0)
    assert np.isnan(positions[1]) and np.isnan(stiffnesses[1])  # not moved by it
    assert trajectory.sample(2.0)[0][0] == pytest.approx(0.0)
    assert trajectory.sample(10.0)[0][0] == -0.5 and trajectory.sample(-1.0)[0][0] == 0.0


@pytest.mark.parametrize('times, positions, match', [
    ([], np.zeros((0, 1)), 'non-empty'),
    ([1.0, 0.5], [[0.0], [0.0]], 'non-decreasing'),
    ([-1.0], [[0.0]], '>= 0'),
    ([0.0, 1.0], [[0.0], [math.nan]], 'every point or at none'),
    ([0.0], [[0.0, 1.0]], 'shape'),
])
def test_malformed_trajectories_are_refused(times, positions, match):
    stiffnesses = np.ones((len(times), 1)) if len(times) else np.zeros((0, 1))
    with pytest.raises(ValueError, match=match):
        ReferenceTrajectory(times, positions, stiffnesses)


def test_a_preset_is_the_stiffness_of_that_fraction_of_the_largest_co_contraction():
    model = QbmoveModel(max_preset=0.6)
    # Eq. 5 with symmetric springs at equilibrium: S = 2 a k cosh(a u), u = preset * max_preset.
    expected = [2 * A * K * math.cosh(A * u) for u in (0.0, 0.3, 0.6)]
    got = preset_stiffness(model, [0.2, 0.2, -0.4], [0.0, 0.5, 1.0])
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    assert np.isnan(preset_stiffness(model, [0.0], [math.nan])[0])
    with pytest.raises(ValueError, match=r'\[0, 1\]'):
        preset_stiffness(model, [0.0], [1.5])
