"""Tests of the perturbing robot: motion bounds and profile, contact force, F/T noise and bias."""

import math

import numpy as np
import pytest

from vsa_ros.sim.perturber import (
    ContactModel,
    ForceTorqueSensor,
    minimum_jerk,
    Perturber,
    RandomPerturbation,
)

CENTRE = np.array([0.05, 0.30])


def test_target_stays_within_article_bounds_and_reaches_them():
    motion = RandomPerturbation(CENTRE, amplitude=0.015, move_duration=0.3,
                                dwell_duration=0.1, seed=3)
    times = np.arange(0.0, 120.0, 0.005)
    positions = np.array([motion.target(t)[0] for t in times])
    offsets = positions - CENTRE
    # The article: at most 1.5 cm each way around the equilibrium.
    assert np.max(np.abs(offsets)) <= 0.015 + 1e-12
    # And the random waypoints really use the range in both axes (uniform in the square: over
    # 300 waypoints the largest excursion is within 0.5 mm of the edge).
    assert np.all(np.max(np.abs(offsets), axis=0) > 0.0145)
    # Uniform waypoints have std A / sqrt(3) = 8.66 mm per axis; the path between them is
    # slightly shrunk towards the centre, so bracket the std loosely.
    std = offsets.std(axis=0)
    assert np.all(std > 0.006) and np.all(std < 0.0095)
    # Both directions excited independently: the X and Y offsets are uncorrelated.
    assert abs(np.corrcoef(offsets.T)[0, 1]) < 0.15


def test_target_starts_at_centre_and_is_continuous_and_quasi_static():
    motion = RandomPerturbation(CENTRE, amplitude=0.015, move_duration=0.6,
                                dwell_duration=0.2, seed=1)
    position, velocity = motion.target(0.0)
    np.testing.assert_array_equal(position, CENTRE)
    np.testing.assert_array_equal(velocity, 0.0)
    dt = 1e-3
    times = np.arange(0.0, 20.0, dt)
    samples = [motion.target(t) for t in times]
    positions = np.array([p for p, _ in samples])
    velocities = np.array([v for _, v in samples])
    # Continuous position: no jump larger than the speed bound allows in one step.
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    assert steps.max() <= motion.max_speed * dt * 1.001
    # The reported velocity is the derivative of the position (central differences).
    numeric = (positions[2:] - positions[:-2]) / (2 * dt)
    np.testing.assert_allclose(velocities[1:-1], numeric, atol=2e-4)
    # Quasi-static: peak speed is below 1.875 * diagonal / move = 0.133 m/s.
    assert np.linalg.norm(velocities, axis=1).max() <= 1.875 * 0.015 * 2 * math.sqrt(2) / 0.6
    # Dwell: the target is at rest at the waypoint during the last 0.2 s of each period.
    for segment in range(1, 10):
        t_dwell = segment * 0.8 + 0.7
        position, velocity = motion.target(t_dwell)
        np.testing.assert_array_equal(velocity, 0.0)
        np.testing.assert_allclose(position, motion.waypoint(segment + 1))


def test_minimum_jerk_profile_values():
    # 10 s^3 - 15 s^4 + 6 s^5 at s = 0.5 is 0.5 and its slope there 30/16.
    assert minimum_jerk(0.0) == (0.0, 0.0)
    assert minimum_jerk(1.0) == (1.0, 0.0)
    blend, rate = minimum_jerk(0.5)
    assert blend == pytest.approx(0.5)
    assert rate == pytest.approx(30.0 / 16.0)


def test_same_seed_same_motion_and_amplitude_limit():
    a = RandomPerturbation(CENTRE, seed=7)
    b = RandomPerturbation(CENTRE, seed=7)
    for t in (0.1, 1.3, 7.77):
        np.testing.assert_array_equal(a.target(t)[0], b.target(t)[0])
    with pytest.raises(ValueError, match='amplitude'):
        RandomPerturbation(CENTRE, amplitude=0.02)
    with pytest.raises(ValueError, match='centre'):
        RandomPerturbation([0.0, math.nan])


def test_sensor_noise_and_bias_statistics():
    bias = np.array([0.3, -0.2, 0.1])
    sensor = ForceTorqueSensor(force_noise_std=0.08, torque_noise_std=0.002,
                               force_bias=bias, seed=11)
    true_force = np.array([1.5, -2.0])
    readings = np.array([sensor.measure(true_force)[0] for _ in range(20000)])
    error = readings - np.array([1.5, -2.0, 0.0])
    # Mean error is the bias (standard error 0.08 / sqrt(20000) = 5.7e-4 N).
    np.testing.assert_allclose(error.mean(axis=0), bias, atol=3e-3)
    # Standard deviation is the configured noise (relative standard error 0.5 %).
    np.testing.assert_allclose(error.std(axis=0), 0.08, rtol=0.03)
    # White: successive noise samples are uncorrelated.
    centred = error[:, 0] - error[:, 0].mean()
    lag1 = np.dot(centred[1:], centred[:-1]) / np.dot(centred, centred)
    assert abs(lag1) < 0.03


def test_sensor_drawn_bias_is_constant_and_seeded():
    a = ForceTorqueSensor(seed=5)
    b = ForceTorqueSensor(seed=5)
    np.testing.assert_array_equal(a.force_bias, b.force_bias)
    assert np.any(a.force_bias != 0.0)
    first = a.force_bias.copy()
    for _ in range(10):
        a.measure([0.0, 0.0])
    np.testing.assert_array_equal(a.force_bias, first)
    noiseless = ForceTorqueSensor(force_noise_std=0.0, bias_std=0.0, seed=1)
    force, _ = noiseless.measure([1.0, 2.0])
    np.testing.assert_array_equal(force, [1.0, 2.0, 0.0])


def test_contact_is_a_spring_damper_towards_the_target():
    contact = ContactModel(stiffness=1.0e4, damping=10.0)
    force = contact.force(np.array([0.01, 0.0]), np.array([0.0, 0.1]),
                          np.array([0.0, 0.0]), np.array([0.0, 0.0]))
    # 1e4 N/m * 1 cm = 100 N along X; 10 N*s/m * 0.1 m/s = 1 N along Y.
    np.testing.assert_allclose(force, [100.0, 1.0])
    perturber = Perturber(RandomPerturbation(CENTRE, seed=0), contact,
                          ForceTorqueSensor(force_noise_std=0.0, bias_std=0.0))
    # At t = 0 the target is the centre: an EE at the centre at rest feels no force.
    np.testing.assert_allclose(perturber.contact_force(0.0, CENTRE, np.zeros(2)), 0.0)
    sample = perturber.sample(0.0, CENTRE, 0.5, np.array([0.5, -0.5]))
    np.testing.assert_allclose(sample.measured_force, [0.5, -0.5, 0.0])
    np.testing.assert_allclose(sample.target, CENTRE)
    with pytest.raises(ValueError, match='stiffness'):
        ContactModel(stiffness=-1.0)
