"""
Tests of the Cartesian stiffness estimator (method.md eq. 16-21) on synthetic springs.

Expected values come from the spec (the article's matrices), from closed-form formulas, or from
the known spring the synthetic data were generated with, never from the code under test.
"""

import math

import numpy as np
import pytest

from vsa_ros.core.estimation import (
    ellipse,
    estimate_stiffness,
    is_positive_definite,
    OnlineStiffnessEstimator,
    orientation_error,
    orientation_error_percent,
    relative_error,
)

# method.md, "Article experiment".
ARTICLE_COMMANDED = np.array([[77.0128, 0.0019], [0.0019, 308.1533]])
ARTICLE_ESTIMATED = np.array([[88.6916, 21.4254], [21.4254, 326.0492]])

NON_DIAGONAL = np.array([[300.0, 80.0], [80.0, 150.0]])

# Realistic perturbation set-up: the article moves the end effector at most 1.5 cm each way; the
# F/T sensor (an Axia80 in the article) has a bias of the order of a newton and noise of a tenth.
MAX_PERTURBATION = 0.015
EQUILIBRIUM = np.array([0.45, 0.25])
FT_BIAS = np.array([1.5, -0.8])
FT_NOISE = 0.2


def rotation(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def closed_form_major_axis(k):
    # Orientation of the principal axis of a symmetric 2x2 matrix, 0.5 atan2(2 k12, k11 - k22):
    # the direction of the largest eigenvalue, in (-pi/2, pi/2].
    return 0.5 * math.atan2(2.0 * k[0, 1], k[0, 0] - k[1, 1])


def perturbation_data(k, rng, n=300, noise=FT_NOISE, bias=FT_BIAS, equilibrium=EQUILIBRIUM):
    """Random XY perturbations around the equilibrium and the forces that hold them (eq. 17)."""
    positions = equilibrium + rng.uniform(-MAX_PERTURBATION, MAX_PERTURBATION, size=(n, 2))
    forces = (positions - equilibrium) @ np.asarray(k).T + bias
    forces = forces + rng.normal(0.0, noise, size=(n, 2))
    return positions, forces


def with_outliers(forces, rng, fraction=0.1, magnitude=15.0):
    """Replace a fraction of the samples by contact spikes (collisions, cable snags)."""
    n = forces.shape[0]
    index = rng.choice(n, size=int(round(fraction * n)), replace=False)
    corrupted = forces.copy()
    corrupted[index] += rng.uniform(-magnitude, magnitude, size=(index.size, 2))
    return corrupted, index


# ----------------------------------------------------------------------------- article figures


def test_article_matrices_give_its_orientation_error():
    angle_commanded = closed_form_major_axis(ARTICLE_COMMANDED)
    angle_estimated = closed_form_major_axis(ARTICLE_ESTIMATED)
    expected_deg = abs(math.degrees(angle_commanded - angle_estimated))
    expected_percent = expected_deg / 180.0 * 100.0
    # Both major axes are close to Y (k22 dominates): 89.9995 deg and 84.883 deg.
    assert math.degrees(angle_commanded) == pytest.approx(89.9995, abs=1e-3)
    assert math.degrees(angle_estimated) == pytest.approx(84.8832, abs=1e-3)

    degrees = orientation_error(ARTICLE_COMMANDED, ARTICLE_ESTIMATED)
    percent = orientation_error_percent(ARTICLE_COMMANDED, ARTICLE_ESTIMATED)
    assert degrees == pytest.approx(expected_deg, abs=1e-9)
    assert percent == pytest.approx(expected_percent, abs=1e-9)
    # The article reports 2.8 %; the exact figure is 2.842 % (5.116 deg).
    assert round(percent, 1) == 2.8
    assert percent == pytest.approx(2.8424, abs=1e-4)


def test_article_ellipse_axes_are_eigenvalues():
    semi_axes, angle = ellipse(ARTICLE_ESTIMATED)
    k11, k12, k22 = ARTICLE_ESTIMATED[0, 0], ARTICLE_ESTIMATED[0, 1], ARTICLE_ESTIMATED[1, 1]
    mean, radius = 0.5 * (k11 + k22), math.hypot(0.5 * (k11 - k22), k12)
    np.testing.assert_allclose(semi_axes, [mean + radius, mean - radius], rtol=1e-12)
    assert angle == pytest.approx(closed_form_major_axis(ARTICLE_ESTIMATED), abs=1e-12)


# ----------------------------------------------------------------------------- batch estimate


def test_noise_free_data_solve_eq18_exactly_and_reestimate_forces():
    rng = np.random.default_rng(0)
    positions, forces = perturbation_data(NON_DIAGONAL, rng, n=20, noise=0.0, bias=np.zeros(2))
    est = estimate_stiffness(positions, forces, EQUILIBRIUM, fit_bias=False)
    np.testing.assert_allclose(est.matrix, NON_DIAGONAL, rtol=1e-10)
    np.testing.assert_allclose(est.bias, [0.0, 0.0])
    np.testing.assert_allclose(est.predict_forces(positions), forces, atol=1e-10)  # eq. 21
    assert est.residual_rms < 1e-10
    assert est.r_squared == pytest.approx(1.0)
    assert est.positive_definite


def test_matches_the_article_pseudoinverse_of_eq18():
    # Build the 2N x 3 system of eq. 18 by hand and solve it with the pseudoinverse, as the
    # article does; the package's unweighted fit with a known equilibrium must agree.
    rng = np.random.default_rng(1)
    positions, forces = perturbation_data(ARTICLE_COMMANDED, rng, n=50, bias=np.zeros(2))
    dx = positions - EQUILIBRIUM
    rows, rhs = [], []
    for (ddx, ddy), (fx, fy) in zip(dx, forces):
        rows.append([ddx, ddy, 0.0])
        rhs.append(fx)
        rows.append([0.0, ddx, ddy])
        rhs.append(fy)
    k11, k12, k22 = np.linalg.pinv(np.array(rows)) @ np.array(rhs)
    est = estimate_stiffness(positions, forces, EQUILIBRIUM, fit_bias=False)
    np.testing.assert_allclose(est.stiffness_vector, [k11, k12, k22], rtol=1e-9)


@pytest.mark.parametrize('true_k', [ARTICLE_COMMANDED, NON_DIAGONAL,
                                    rotation(0.6) @ np.diag([400.0, 60.0]) @ rotation(0.6).T],
                         ids=['article-commanded', 'non-diagonal', 'rotated'])
@pytest.mark.parametrize('seed', [11, 12, 13])
def test_unknown_equilibrium_and_bias_within_2_percent(true_k, seed):
    rng = np.random.default_rng(seed)
    positions, forces = perturbation_data(true_k, rng)
    est = estimate_stiffness(positions, forces)
    error = relative_error(true_k, est.matrix)
    assert error < 0.02, f'relative Frobenius error {error:.4f}'
    # Bias and equilibrium cannot be told apart without one of them: bias is not reported.
    assert est.bias is None and est.equilibrium is None
    # The fitted force at the true equilibrium is the bias, within noise.
    np.testing.assert_allclose(est.predict_forces(EQUILIBRIUM), FT_BIAS, atol=0.1)
    assert est.residual_rms == pytest.approx(FT_NOISE, rel=0.15)
    assert est.force_noise_std == pytest.approx(FT_NOISE, rel=0.15)
    assert est.n_samples == 300
    assert 1.0 <= est.condition_number < 1.5  # uniform XY perturbations excite both directions


def test_known_equilibrium_fits_the_ft_bias():
    rng = np.random.default_rng(21)
    positions, forces = perturbation_data(NON_DIAGONAL, rng)
    est = estimate_stiffness(positions, forces, EQUILIBRIUM)
    assert relative_error(NON_DIAGONAL, est.matrix) < 0.02
    np.testing.assert_allclose(est.bias, FT_BIAS, atol=0.05)
    np.testing.assert_allclose(est.equilibrium, EQUILIBRIUM)


def test_zero_bias_identifies_the_equilibrium():
    rng = np.random.default_rng(22)
    positions, forces = perturbation_data(NON_DIAGONAL, rng, bias=np.zeros(2))
    est = estimate_stiffness(positions, forces, fit_bias=False)
    np.testing.assert_allclose(est.bias, [0.0, 0.0])
    # Noise 0.2 N on a 150-300 N/m spring: the equilibrium comes out to a fraction of a mm.
    np.testing.assert_allclose(est.equilibrium, EQUILIBRIUM, atol=3e-4)


def test_ignoring_a_bias_with_a_known_equilibrium_is_worse():
    # Why the bias is fitted: with a 1.5 N F/T offset and a fixed equilibrium, plain eq. 18
    # mistakes the offset for stiffness.
    rng = np.random.default_rng(23)
    positions, forces = perturbation_data(ARTICLE_COMMANDED, rng)
    with_bias = estimate_stiffness(positions, forces, EQUILIBRIUM)
    without_bias = estimate_stiffness(positions, forces, EQUILIBRIUM, fit_bias=False)
    assert relative_error(ARTICLE_COMMANDED, with_bias.matrix) < 0.02
    assert without_bias.residual_rms > 3 * with_bias.residual_rms


def test_sample_weights_act_as_repeated_samples():
    rng = np.random.default_rng(24)
    positions, forces = perturbation_data(NON_DIAGONAL, rng, n=40)
    weights = np.ones(40)
    weights[:10] = 2.0
    weighted = estimate_stiffness(positions, forces, weights=weights)
    repeated = estimate_stiffness(np.vstack([positions, positions[:10]]),
                                  np.vstack([forces, forces[:10]]))
    np.testing.assert_allclose(weighted.matrix, repeated.matrix, rtol=1e-9)
    np.testing.assert_allclose(weighted.offset, repeated.offset, atol=1e-9)


# ----------------------------------------------------------------------------- outliers


@pytest.mark.parametrize('loss', ['huber', 'soft_l1', 'cauchy'])
@pytest.mark.parametrize('true_k', [ARTICLE_COMMANDED, NON_DIAGONAL],
                         ids=['article-commanded', 'non-diagonal'])
def test_robust_loss_survives_10_percent_outliers(loss, true_k):
    rng = np.random.default_rng(31)
    positions, clean = perturbation_data(true_k, rng)
    forces, outliers = with_outliers(clean, rng)
    plain = estimate_stiffness(positions, forces)
    robust = estimate_stiffness(positions, forces, loss=loss)
    plain_error = relative_error(true_k, plain.matrix)
    robust_error = relative_error(true_k, robust.matrix)
    assert robust.success, robust.message
    assert robust_error < 0.05, f'{loss}: {robust_error:.4f}'
    # Plain least squares misses the 2 % mark and is several times worse.
    assert plain_error > 0.02, f'plain least squares: {plain_error:.4f}'
    assert plain_error > 3 * robust_error, (plain_error, robust_error)
    # The outliers are the samples the robust fit trusts least.
    inliers = np.setdiff1d(np.arange(positions.shape[0]), outliers)
    assert np.median(robust.sample_weights[outliers]) < 0.5 * np.median(
        robust.sample_weights[inliers])


def test_robust_loss_on_clean_data_is_as_good_as_least_squares():
    rng = np.random.default_rng(32)
    positions, forces = perturbation_data(NON_DIAGONAL, rng)
    robust = estimate_stiffness(positions, forces, loss='huber')
    assert robust.success
    assert relative_error(NON_DIAGONAL, robust.matrix) < 0.02


def test_robust_iteration_limit_is_reported_not_raised():
    rng = np.random.default_rng(33)
    positions, clean = perturbation_data(NON_DIAGONAL, rng)
    forces, _ = with_outliers(clean, rng)
    est = estimate_stiffness(positions, forces, loss='cauchy', max_iter=1)
    assert not est.success
    assert 'did not converge' in est.message


# ----------------------------------------------------------------------------- uncertainty


@pytest.mark.parametrize('loss', ['linear', 'huber'])
def test_uncertainty_is_calibrated(loss):
    # Over many independent experiments the true parameter lies within 2 standard errors in
    # about 95.4 % of them (binomial sd over 300 runs: 1.2 %).
    true_k = NON_DIAGONAL
    truth = np.array([true_k[0, 0], true_k[0, 1], true_k[1, 1]])
    runs = 300
    inside = np.zeros(3)
    for seed in range(runs):
        rng = np.random.default_rng(1000 + seed)
        positions, forces = perturbation_data(true_k, rng, n=40, noise=0.5)
        est = estimate_stiffness(positions, forces, loss=loss)
        inside += np.abs(est.stiffness_vector - truth) <= 2.0 * est.std_errors
    coverage = inside / runs
    assert np.all(coverage > 0.91) and np.all(coverage < 0.99), coverage


def test_covariance_shapes_and_consistency():
    rng = np.random.default_rng(41)
    positions, forces = perturbation_data(NON_DIAGONAL, rng)
    est = estimate_stiffness(positions, forces)
    assert est.covariance.shape == (3, 3)
    assert est.parameter_covariance.shape == (5, 5)
    np.testing.assert_allclose(est.covariance, est.covariance.T)
    np.testing.assert_allclose(est.std_errors, np.sqrt(np.diag(est.covariance)))
    assert np.all(np.linalg.eigvalsh(est.covariance) > 0)
    # Standard error of k11 from the closed form sigma / sqrt(sum dx^2) (the k11 column of eq. 18
    # touches only the F_x equations, and with k12 and the offset decoupled by the roughly
    # symmetric design, this is its variance to first order).
    dx = positions[:, 0] - positions[:, 0].mean()
    approx = FT_NOISE / math.sqrt(np.sum(dx ** 2))
    assert est.std_errors[0] == pytest.approx(approx, rel=0.2)


# ----------------------------------------------------------------------------- refusals


def test_motion_along_one_line_is_refused():
    rng = np.random.default_rng(51)
    t = rng.uniform(-MAX_PERTURBATION, MAX_PERTURBATION, size=200)
    direction = np.array([math.cos(0.5), math.sin(0.5)])
    positions = EQUILIBRIUM + t[:, None] * direction
    forces = (positions - EQUILIBRIUM) @ NON_DIAGONAL.T + rng.normal(0, FT_NOISE, (200, 2))
    with pytest.raises(ValueError, match='do not excite both directions'):
        estimate_stiffness(positions, forces)
    # Still refused with a known equilibrium and with a little sideways jitter (20 um).
    with pytest.raises(ValueError, match='do not excite both directions'):
        estimate_stiffness(positions, forces, EQUILIBRIUM, fit_bias=False)
    jittered = positions + rng.normal(0.0, 2e-5, size=positions.shape)
    with pytest.raises(ValueError, match='do not excite both directions'):
        estimate_stiffness(jittered, forces)


def test_motion_along_x_only_names_the_missing_direction():
    rng = np.random.default_rng(52)
    positions = np.column_stack([rng.uniform(-0.01, 0.01, 50), np.zeros(50)]) + EQUILIBRIUM
    forces = rng.normal(0, 1, (50, 2))
    with pytest.raises(ValueError, match='along 90.0 deg|along -90.0 deg'):
        estimate_stiffness(positions, forces)


def test_tiny_perturbations_are_refused():
    rng = np.random.default_rng(53)
    positions = EQUILIBRIUM + rng.uniform(-5e-5, 5e-5, size=(100, 2))
    forces = rng.normal(0, FT_NOISE, (100, 2))
    with pytest.raises(ValueError, match='min_displacement'):
        estimate_stiffness(positions, forces)


def test_no_motion_is_refused():
    positions = np.tile(EQUILIBRIUM, (10, 1))
    with pytest.raises(ValueError, match='do not move'):
        estimate_stiffness(positions, np.zeros((10, 2)))


@pytest.mark.parametrize('bad', [np.nan, np.inf, -np.inf])
def test_non_finite_input_is_refused(bad):
    rng = np.random.default_rng(54)
    positions, forces = perturbation_data(NON_DIAGONAL, rng, n=20)
    broken = positions.copy()
    broken[3, 1] = bad
    with pytest.raises(ValueError, match='positions'):
        estimate_stiffness(broken, forces)
    broken = forces.copy()
    broken[7, 0] = bad
    with pytest.raises(ValueError, match='forces'):
        estimate_stiffness(positions, broken)
    with pytest.raises(ValueError, match='equilibrium'):
        estimate_stiffness(positions, forces, equilibrium=[0.4, bad])


def test_malformed_input_is_refused():
    rng = np.random.default_rng(55)
    positions, forces = perturbation_data(NON_DIAGONAL, rng, n=20)
    with pytest.raises(ValueError, match='positions'):
        estimate_stiffness(positions[:, :1], forces)
    with pytest.raises(ValueError, match='forces'):
        estimate_stiffness(positions, forces.ravel())
    with pytest.raises(ValueError, match='same number of samples'):
        estimate_stiffness(positions, forces[:-1])
    with pytest.raises(ValueError, match='at least 3 samples'):
        estimate_stiffness(positions[:2], forces[:2])
    with pytest.raises(ValueError, match='weights'):
        estimate_stiffness(positions, forces, weights=-np.ones(20))
    with pytest.raises(ValueError, match='weights'):
        estimate_stiffness(positions, forces, weights=np.ones(3))
    with pytest.raises(ValueError, match='loss'):
        estimate_stiffness(positions, forces, loss='l2')
    with pytest.raises(TypeError, match='unknown option'):
        estimate_stiffness(positions, forces, robustness='huber')
    est = estimate_stiffness(positions, forces)
    with pytest.raises(ValueError, match='positions'):
        est.predict_forces(np.zeros((4, 3)))


# ----------------------------------------------------------------------------- online


def stream(k, rng, n, noise=FT_NOISE):
    positions, forces = perturbation_data(k, rng, n=n, noise=noise)
    return list(zip(positions, forces))


def test_online_forgetting_tracks_a_step_change():
    rng = np.random.default_rng(61)
    before, after = ARTICLE_COMMANDED, NON_DIAGONAL
    online = OnlineStiffnessEstimator(window=None, forgetting=0.98)
    for position, force in stream(before, rng, 600):
        online.add(position, force)
    assert relative_error(before, online.estimate().matrix) < 0.03
    samples_after = stream(after, rng, 400)
    for position, force in samples_after[:20]:
        online.add(position, force)
    # Shortly after the step the estimate is between the two.
    assert relative_error(after, online.estimate().matrix) > 0.1
    for position, force in samples_after[20:]:
        online.add(position, force)
    assert relative_error(after, online.estimate().matrix) < 0.03
    # The memory is bounded by the forgetting horizon (0.98^n < 1e-6 past ~685 samples).
    assert online.n_samples <= 700


def test_online_window_matches_batch_on_the_newest_samples():
    rng = np.random.default_rng(62)
    samples = stream(NON_DIAGONAL, rng, 250)
    online = OnlineStiffnessEstimator(window=100)
    for position, force in samples:
        online.add(position, force)
    assert online.n_samples == 100
    positions = np.array([p for p, _ in samples[-100:]])
    forces = np.array([f for _, f in samples[-100:]])
    np.testing.assert_allclose(online.estimate().matrix,
                               estimate_stiffness(positions, forces).matrix, rtol=1e-12)


def test_online_max_age_uses_given_stamps_only():
    rng = np.random.default_rng(63)
    online = OnlineStiffnessEstimator(window=None, max_age=1.0, loss='huber')
    for i, (position, force) in enumerate(stream(ARTICLE_COMMANDED, rng, 300)):
        online.add(position, force, stamp=0.01 * i)  # 100 Hz for 3 s
    for i, (position, force) in enumerate(stream(NON_DIAGONAL, rng, 300)):
        online.add(position, force, stamp=3.0 + 0.01 * i)
    est = online.estimate(now=6.0)
    assert online.n_samples == 100  # stamps within [5, 6): the last second
    assert relative_error(NON_DIAGONAL, est.matrix) < 0.03
    with pytest.raises(ValueError, match='out of order'):
        online.add(EQUILIBRIUM, FT_BIAS, stamp=2.0)
    with pytest.raises(ValueError, match='stamp is required'):
        online.add(EQUILIBRIUM, FT_BIAS)
    assert online.n_samples == 100


def test_online_refuses_bad_samples_and_resets():
    rng = np.random.default_rng(64)
    online = OnlineStiffnessEstimator(window=50)
    for position, force in stream(NON_DIAGONAL, rng, 50):
        online.add(position, force)
    with pytest.raises(ValueError, match='position'):
        online.add([np.nan, 0.0], [0.0, 0.0])
    with pytest.raises(ValueError, match='force'):
        online.add([0.4, 0.3], [0.0, np.inf])
    assert online.n_samples == 50
    online.reset()
    assert online.n_samples == 0
    with pytest.raises(ValueError, match='at least 3 samples'):
        online.estimate()


def test_online_configuration_is_validated_at_construction():
    with pytest.raises(ValueError, match='window'):
        OnlineStiffnessEstimator(window=2)
    with pytest.raises(ValueError, match='forgetting'):
        OnlineStiffnessEstimator(forgetting=1.5)
    with pytest.raises(ValueError, match='loss'):
        OnlineStiffnessEstimator(loss='l2')
    with pytest.raises(TypeError, match='weights'):
        OnlineStiffnessEstimator(weights=np.ones(3))


# ----------------------------------------------------------------------------- ellipses


@pytest.mark.parametrize('a, b, expected_angle',
                         [(300.0, 100.0, 0.0), (100.0, 300.0, math.pi / 2)])
def test_ellipse_of_a_diagonal_matrix(a, b, expected_angle):
    semi_axes, angle = ellipse(np.diag([a, b]))
    np.testing.assert_allclose(semi_axes, [max(a, b), min(a, b)])
    assert angle == pytest.approx(expected_angle, abs=1e-12)


@pytest.mark.parametrize('theta_deg', [-89.0, -45.0, -10.0, 0.0, 30.0, 60.0, 90.0, 120.0, 200.0])
def test_ellipse_of_a_rotated_matrix(theta_deg):
    theta = math.radians(theta_deg)
    k = rotation(theta) @ np.diag([500.0, 80.0]) @ rotation(theta).T
    semi_axes, angle = ellipse(k)
    np.testing.assert_allclose(semi_axes, [500.0, 80.0], rtol=1e-12)
    assert -math.pi / 2 < angle <= math.pi / 2
    # The major axis is the rotated X axis, a direction modulo 180 deg.
    folded = (theta + math.pi / 2) % math.pi - math.pi / 2
    if folded == -math.pi / 2:
        folded = math.pi / 2
    assert angle == pytest.approx(folded, abs=1e-9)
    # And the axis is an eigenvector: K v = lambda_max v.
    v = np.array([math.cos(angle), math.sin(angle)])
    np.testing.assert_allclose(k @ v, 500.0 * v, atol=1e-9)


@pytest.mark.parametrize('theta_deg, delta_deg, expected', [
    (10.0, 30.0, 30.0), (80.0, 20.0, 20.0), (0.0, 100.0, 80.0), (45.0, -170.0, 10.0),
    (-60.0, 180.0, 0.0), (0.0, 90.0, 90.0)])
def test_orientation_error_is_the_angle_between_axes_modulo_180(theta_deg, delta_deg, expected):
    def spring(angle_deg):
        r = rotation(math.radians(angle_deg))
        return r @ np.diag([400.0, 100.0]) @ r.T

    k_ref, k = spring(theta_deg), spring(theta_deg + delta_deg)
    assert orientation_error(k_ref, k) == pytest.approx(expected, abs=1e-7)
    assert orientation_error(k, k_ref) == pytest.approx(expected, abs=1e-7)
    assert orientation_error_percent(k_ref, k) == pytest.approx(expected / 1.8, abs=1e-7)


def test_isotropic_matrix_has_no_orientation():
    semi_axes, angle = ellipse(200.0 * np.eye(2))
    np.testing.assert_allclose(semi_axes, [200.0, 200.0])
    assert angle == 0.0
    assert math.isnan(orientation_error(200.0 * np.eye(2), NON_DIAGONAL))


def test_ellipse_refuses_non_symmetric_or_non_finite_matrices():
    with pytest.raises(ValueError, match='symmetric'):
        ellipse([[1.0, 2.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match='NaN or inf'):
        ellipse([[1.0, np.nan], [np.nan, 1.0]])
    with pytest.raises(ValueError, match='k_ref'):
        orientation_error(np.eye(3), np.eye(2))


@pytest.mark.parametrize('matrix, expected', [
    ([[300.0, 40.0], [40.0, 120.0]], True),
    ([[-300.0, -40.0], [-40.0, -120.0]], False),     # a flipped force sign
    ([[100.0, 0.0], [0.0, -50.0]], False),            # indefinite
    ([[100.0, 100.0], [100.0, 100.0]], False),        # singular
    ([[1.0, 0.0], [0.0, float('nan')]], False),
    ([[1.0, 0.0, 0.0]], False),
])
def test_is_positive_definite(matrix, expected):
    assert is_positive_definite(matrix) is expected


def test_discard_newer_than_removes_only_the_samples_stamped_after():
    online = OnlineStiffnessEstimator(window=None)
    assert online.last_stamp == -math.inf
    for stamp in (1.0, 2.0, 3.0, 3.5):
        online.add((0.0, 0.0), (0.0, 0.0), stamp=stamp)
    assert online.discard_newer_than(2.5) == 2
    assert online.n_samples == 2 and online.last_stamp == 2.0
    online.add((0.0, 0.0), (0.0, 0.0), stamp=2.6)    # in order again after the cut
    assert online.discard_newer_than(10.0) == 0 and online.n_samples == 3
