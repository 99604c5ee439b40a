"""Tests of the article Fig. 3 training patterns (method.md, training data for the actuator)."""

import math

import numpy as np
import pytest

from vsa_ros.core.training_patterns import RestPacer, training_pattern, training_sequence

DEG = math.pi / 180.0


def _mean_difference_deg(references):
    q1, q2 = references[:, 0], references[:, 1]
    return np.degrees((q1 + q2) / 2), np.degrees(q1 - q2)


def test_pattern1_constant_differences_swept_in_5_degree_steps():
    references = training_pattern(1, alternate=False)
    assert references.shape == (5 * 37, 2)
    mean, difference = _mean_difference_deg(references)
    for i, expected in enumerate([0, 20, 40, 60, 70]):
        block = slice(37 * i, 37 * (i + 1))
        np.testing.assert_allclose(difference[block], expected, atol=1e-9)
        np.testing.assert_allclose(mean[block], np.arange(-90, 91, 5), atol=1e-9)


def test_pattern1_alternates_direction_so_motors_never_jump():
    references = training_pattern(1)
    mean, difference = _mean_difference_deg(references)
    np.testing.assert_allclose(mean[37:74], np.arange(90, -91, -5), atol=1e-9)
    # Largest step between consecutive references: 5 deg of mean plus 10 deg of half difference.
    assert np.max(np.abs(np.diff(references, axis=0))) <= 15 * DEG + 1e-12
    # All five differences are still covered with the full sweep each.
    for expected in [0, 20, 40, 60, 70]:
        assert np.count_nonzero(np.isclose(difference, expected)) == 37


@pytest.mark.parametrize('number, cycles', [(2, 1), (3, 2), (4, 3), (5, 4)])
def test_patterns_2_to_5_sweep_mean_and_oscillate_difference(number, cycles):
    references = training_pattern(number)
    mean, difference = _mean_difference_deg(references)
    np.testing.assert_allclose(mean, np.arange(-90, 91, 5), atol=1e-9)
    assert np.all(np.abs(difference) <= 60 + 1e-9)
    assert difference[0] == pytest.approx(0.0, abs=1e-9)
    assert difference[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.max(difference) > 45 and np.min(difference) < -45
    # Count up/down cycles from the sign changes of the slope: two turning points per cycle.
    slope = np.sign(np.diff(difference))
    slope = slope[slope != 0]
    turns = np.count_nonzero(slope[1:] != slope[:-1])
    assert turns == 2 * cycles


def test_every_pattern_respects_the_activation_limit():
    limit = 26000 * 2 * math.pi / 65536  # qbmove-protocol.md §2, ~142.8 deg
    for number in range(1, 6):
        assert np.max(np.abs(training_pattern(number))) < limit
    assert np.degrees(np.max(np.abs(training_pattern(1)))) == pytest.approx(125.0)


def test_out_of_limit_settings_are_refused():
    with pytest.raises(ValueError, match='motor_limit'):
        training_pattern(1, mean_range_deg=(-150.0, 150.0))
    with pytest.raises(ValueError, match='number'):
        training_pattern(6)
    with pytest.raises(TypeError, match='number'):
        training_pattern(1.0)
    with pytest.raises(ValueError, match='step_deg'):
        training_pattern(2, step_deg=7.0)


def test_sequence_timestamps_and_hold():
    sequence = training_sequence(step_duration=0.25, start_time=10.0, repeats=2)
    n_pass = 5 * 37 + 4 * 37
    assert len(sequence) == 2 * n_pass
    np.testing.assert_allclose(np.diff(sequence.times), 0.25)
    assert sequence.times[0] == 10.0
    assert sequence.end_time == pytest.approx(10.0 + 0.25 * 2 * n_pass)
    np.testing.assert_array_equal(np.unique(sequence.pattern), [1, 2, 3, 4, 5])
    np.testing.assert_allclose(sequence.q1[:n_pass], sequence.q1[n_pass:])
    # Zero-order hold: anywhere inside a step gives that step's reference.
    q1, q2 = sequence.reference_at(sequence.times[7] + 0.2)
    assert q1 == sequence.q1[7] and q2 == sequence.q2[7]
    q1, _ = sequence.reference_at(sequence.end_time + 5.0)
    assert q1 == sequence.q1[-1]
    # Settled only after settle_fraction (0.6) of the step.
    t0 = sequence.times[3]
    np.testing.assert_array_equal(sequence.settled([t0 + 0.1, t0 + 0.16, t0 + 0.24]),
                                  [False, True, True])
    assert not sequence.settled(9.99) and not sequence.settled(sequence.end_time + 0.1)
    np.testing.assert_allclose(sequence.sample_times, sequence.times + 0.25)


def test_sequence_validation():
    with pytest.raises(ValueError, match='step_duration'):
        training_sequence(step_duration=0.0)
    with pytest.raises(ValueError, match='repeats'):
        training_sequence(repeats=0)
    with pytest.raises(ValueError, match='patterns'):
        training_sequence(patterns=[])
    subset = training_sequence(patterns=[3])
    assert len(subset) == 37 and np.all(subset.pattern == 3)


# -- pacing a step on the measured states -------------------------------------------------------

def _ringing(t, start, amplitude, decay=0.4, omega=20.0):
    # A joint's shaft ringing down after a step at `start` (the arm's link on its spring).
    age = np.maximum(t - start, 0.0)
    return amplitude * np.exp(-age / decay) * np.cos(omega * age)


def test_rest_pacer_ends_a_step_once_every_joint_rested_for_rest_duration():
    pacer = RestPacer(2, rest_duration=0.2, min_hold=0.25, max_hold=5.0)
    pacer.start_step()
    ended = None
    for t in np.arange(0.0, 5.0, 0.01):
        # Joint 0 settles quickly, joint 1 rings for about two seconds.
        shafts = [_ringing(t, 0.0, 0.02, decay=0.05), _ringing(t, 0.0, 0.15, decay=0.4)]
        if pacer.update(t, shafts, [0.3, 0.3], [-0.3, -0.3]):
            ended = t
            break
    assert ended is not None
    # Joint 1's speed (about 20 * 0.15 * exp(-t / 0.4) rad/s) falls under the gate's 0.05 rad/s
    # near t = 1.6 s; then window, min_duration and rest_duration (0.1 + 0.1 + 0.2 s) follow.
    assert 1.6 < ended < 2.6
    assert pacer.end_step() is True and pacer.rested_steps == 1


def test_rest_pacer_gives_up_after_max_hold_and_waits_at_least_min_hold():
    pacer = RestPacer(1, rest_duration=0.2, min_hold=0.5, max_hold=1.0)
    pacer.start_step()
    done = [pacer.update(t, [0.1 * t], [0.1 * t], [0.1 * t]) for t in np.arange(0.0, 1.2, 0.01)]
    assert done.index(True) == 100  # a joint that never rests: 1.0 s
    assert pacer.end_step() is False and pacer.timed_out_steps == 1
    # At rest from the start the step still lasts min_hold (the motion may not show yet).
    pacer.start_step()
    done = [pacer.update(t, [0.0], [0.0], [0.0]) for t in np.arange(0.0, 1.0, 0.01)]
    assert done.index(True) == 50
    # A joint that is not measured (NaN) does not count as resting.
    pacer.start_step()
    assert not any(pacer.update(t, [math.nan], [0.0], [0.0]) for t in np.arange(0.0, 0.99, 0.01))


def test_rest_pacer_refuses_bad_settings():
    with pytest.raises(ValueError, match='n_joints'):
        RestPacer(0)
    with pytest.raises(ValueError, match='max_hold'):
        RestPacer(1, min_hold=1.0, max_hold=0.5)
    with pytest.raises(ValueError, match='rest_duration'):
        RestPacer(1, rest_duration=math.nan)
    with pytest.raises(ValueError, match='3 values'):
        RestPacer(3).update(0.0, [0.0], [0.0], [0.0])
