"""
Tests of vsa_ros.core.kinematics (method.md eq. 7-10).

Expected values come from closed-form geometry, central finite differences, numpy's general
matrix inverse, and the article's own check of the model (method.md, T1-1 solution).

"""

import math

import numpy as np
import pytest

from vsa_ros.core.kinematics import forward_kinematics, PlanarArm, SingularConfigurationError

ARTICLE_ARM = [0.1, 0.1, 0.1, 0.1]


def random_configurations(n_joints, count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-np.pi, np.pi, n_joints), rng.uniform(0.5, 13.0, n_joints)


def central_difference(func, x, h=1e-6):
    """Return d func / dx stacked on the first axis, by central differences."""
    x = np.asarray(x, dtype=float)
    out = []
    for i in range(x.shape[0]):
        step = np.zeros_like(x)
        step[i] = h
        out.append((np.asarray(func(x + step)) - np.asarray(func(x - step))) / (2.0 * h))
    return np.array(out)


# -- construction ----------------------------------------------------------------------------

def test_defaults_follow_the_article_ranges():
    arm = PlanarArm(ARTICLE_ARM)
    assert arm.n_joints == 4
    np.testing.assert_array_equal(arm.joint_limits, np.tile([-math.pi, math.pi], (4, 1)))
    np.testing.assert_array_equal(arm.stiffness_limits, np.tile([0.5, 13.0], (4, 1)))
    assert arm.max_reach == pytest.approx(0.4)
    assert arm.min_reach == 0.0


def test_min_reach_is_the_folded_longest_link():
    arm = PlanarArm([0.3, 0.1, 0.05])
    assert arm.min_reach == pytest.approx(0.15)
    assert arm.max_reach == pytest.approx(0.45)
    assert not arm.in_workspace((0.1, 0.0))
    assert arm.in_workspace((0.0, 0.2))
    assert not arm.in_workspace((0.4, 0.3))


@pytest.mark.parametrize('lengths, match', [
    ([], 'link_lengths'),
    ([[0.1, 0.1]], 'link_lengths'),
    ([0.1, -0.1], 'link_lengths'),
    ([0.1, float('nan')], 'link_lengths'),
])
def test_bad_link_lengths_are_refused(lengths, match):
    with pytest.raises(ValueError, match=match):
        PlanarArm(lengths)


@pytest.mark.parametrize('kwargs, match', [
    ({'joint_limits': [(-1.0, 1.0)]}, 'joint_limits'),
    ({'joint_limits': [(1.0, -1.0), (-1.0, 1.0)]}, 'joint_limits'),
    ({'stiffness_limits': [(0.0, 13.0), (0.5, 13.0)]}, 'stiffness_limits'),
    ({'stiffness_limits': [(0.5, float('inf')), (0.5, 13.0)]}, 'stiffness_limits'),
])
def test_bad_limits_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PlanarArm([0.1, 0.1], **kwargs)


def test_arrays_are_read_only():
    arm = PlanarArm(ARTICLE_ARM)
    with pytest.raises(ValueError):
        arm.link_lengths[0] = 1.0


# -- forward kinematics (eq. 7-9) ------------------------------------------------------------

def test_fk_of_simple_poses():
    arm = PlanarArm([0.3, 0.2, 0.1])
    np.testing.assert_allclose(arm.fk([0.0, 0.0, 0.0]), [0.6, 0.0], atol=1e-15)
    np.testing.assert_allclose(arm.fk([math.pi / 2, 0.0, 0.0]), [0.0, 0.6], atol=1e-15)
    # Each joint bends +90 deg: the tip walks (0.3, 0) -> (0.3, 0.2) -> (0.2, 0.2).
    np.testing.assert_allclose(arm.fk([0.0, math.pi / 2, math.pi / 2]), [0.2, 0.2], atol=1e-15)
    x, y = arm.fk([0.1, 0.2, 0.3])
    assert x == pytest.approx(0.3 * math.cos(0.1) + 0.2 * math.cos(0.3) + 0.1 * math.cos(0.6))
    assert y == pytest.approx(0.3 * math.sin(0.1) + 0.2 * math.sin(0.3) + 0.1 * math.sin(0.6))
    assert arm.orientation([0.1, 0.2, 0.3]) == pytest.approx(0.6)


def test_joint_positions_chain_the_links():
    arm = PlanarArm([0.3, 0.2, 0.1])
    q = np.array([0.4, -1.0, 2.0])
    points = arm.joint_positions(q)
    assert points.shape == (4, 2)
    np.testing.assert_array_equal(points[0], [0.0, 0.0])
    np.testing.assert_allclose(np.linalg.norm(np.diff(points, axis=0), axis=1), [0.3, 0.2, 0.1])
    np.testing.assert_allclose(points[-1], arm.fk(q), atol=1e-15)


@pytest.mark.parametrize('n_joints', [1, 2, 4, 7])
def test_jacobian_matches_finite_differences(n_joints):
    rng = np.random.default_rng(n_joints)
    arm = PlanarArm(rng.uniform(0.05, 0.3, n_joints))
    for q, _ in random_configurations(n_joints, 20, seed=10 + n_joints):
        numeric = central_difference(arm.fk, q).T
        np.testing.assert_allclose(arm.jacobian(q), numeric, atol=1e-9)


# -- the article's check of the model ------------------------------------------------------

def test_article_t1_1_solution_gives_the_published_fk_and_stiffness():
    # method.md: the article's T1-1 solution gives FK = (0.0241, 0.3564) and
    # K_c ~ [[6.2, 6.1], [6.1, 235.0]] through eq. 10 (q and k are quoted to 4 decimals).
    arm = PlanarArm(ARTICLE_ARM)
    q = [1.5707, -0.8605, 0.9859, 0.2777]
    k = [7.1004, 0.5348, 3.5427, 0.6301]
    np.testing.assert_allclose(arm.fk(q), [0.0241, 0.3564], atol=5e-5)
    stiffness = arm.cartesian_stiffness(q, k)
    np.testing.assert_allclose(stiffness, [[6.2, 6.1], [6.1, 235.0]], atol=0.05)


# -- Cartesian stiffness (eq. 10) ------------------------------------------------------------

@pytest.mark.parametrize('n_joints', [2, 3, 4, 6])
def test_cartesian_stiffness_is_the_inverse_compliance(n_joints):
    arm = PlanarArm(np.linspace(0.1, 0.2, n_joints))
    for q, k in random_configurations(n_joints, 30, seed=n_joints):
        jac = arm.jacobian(q)
        expected = np.linalg.inv(jac @ np.diag(1.0 / k) @ jac.T)
        stiffness = arm.cartesian_stiffness(q, k)
        np.testing.assert_allclose(stiffness, expected, rtol=1e-8,
                                   atol=1e-10 * np.max(np.abs(expected)))
        np.testing.assert_array_equal(stiffness, stiffness.T)
        np.testing.assert_allclose(arm.cartesian_compliance(q, k), jac @ np.diag(1 / k) @ jac.T,
                                   rtol=1e-12, atol=1e-18)


def test_two_link_stiffness_equals_the_square_jacobian_formula():
    # With N = 2 the Jacobian is square, so K_c = J^-T K_j J^-1 exactly.
    arm = PlanarArm([0.25, 0.15])
    for q, k in random_configurations(2, 20, seed=3):
        jac_inv = np.linalg.inv(arm.jacobian(q))
        expected = jac_inv.T @ np.diag(k) @ jac_inv
        np.testing.assert_allclose(arm.cartesian_stiffness(q, k), expected, rtol=1e-9)


def test_stiffness_stays_accurate_next_to_a_singularity():
    # Two links of length l, q = (0, eps): det J = l^2 sin(eps), and J^-1 in closed form has
    # no cancellation, so K_c = J^-T K_j J^-1 is an exact reference while the compliance is
    # nearly rank 1 (eigenvalue ratio ~ eps^2 / 16).
    length = 0.1
    arm = PlanarArm([length, length])
    k = np.array([3.0, 7.0])
    for eps in (1e-2, 1e-4, 1e-5):
        s, c = math.sin(eps), math.cos(eps)
        det = length * length * s
        jac_inv = np.array([[length * c, length * s],
                            [-length * (1.0 + c), -length * s]]) / det
        expected = jac_inv.T @ np.diag(k) @ jac_inv
        stiffness = arm.cartesian_stiffness([0.0, eps], k)
        np.testing.assert_allclose(np.diag(stiffness), np.diag(expected), rtol=1e-8)
        assert stiffness[0, 1] == pytest.approx(expected[0, 1], rel=1e-6)


@pytest.mark.parametrize('q', [[0.0, 0.0, 0.0, 0.0], [0.7, 0.0, 0.0, 0.0],
                               [0.7, math.pi, 0.0, math.pi]])
def test_singular_configuration_raises_and_compliance_is_rank_one(q):
    # All links collinear: every Jacobian column is parallel, K_c does not exist.
    arm = PlanarArm(ARTICLE_ARM)
    k = np.full(4, 5.0)
    with pytest.raises(SingularConfigurationError, match='singular'):
        arm.cartesian_stiffness(q, k)
    assert issubclass(SingularConfigurationError, ValueError)
    compliance = arm.cartesian_compliance(q, k)
    assert np.all(np.isfinite(compliance))
    eigenvalues = np.linalg.eigvalsh(compliance)
    assert eigenvalues[0] <= 1e-15 * eigenvalues[1]
    assert eigenvalues[1] > 0.0


def test_one_link_arm_has_no_cartesian_stiffness():
    arm = PlanarArm([0.2])
    np.testing.assert_allclose(arm.fk([math.pi / 2]), [0.0, 0.2], atol=1e-15)
    with pytest.raises(SingularConfigurationError):
        arm.cartesian_stiffness([0.3], [4.0])


# -- analytic derivatives ------------------------------------------------------------------

@pytest.mark.parametrize('n_joints', [2, 4, 5])
def test_compliance_derivatives_match_finite_differences(n_joints):
    arm = PlanarArm(np.linspace(0.08, 0.15, n_joints))
    for q, k in random_configurations(n_joints, 10, seed=20 + n_joints):
        compliance, d_dq, d_dk = arm.compliance_derivatives(q, k)
        np.testing.assert_allclose(compliance, arm.cartesian_compliance(q, k), rtol=1e-12)
        num_q = central_difference(lambda v: arm.cartesian_compliance(v, k), q)
        num_k = central_difference(lambda v: arm.cartesian_compliance(q, v), k)
        np.testing.assert_allclose(d_dq, num_q, atol=1e-10)
        np.testing.assert_allclose(d_dk, num_k, atol=1e-10)


@pytest.mark.parametrize('n_joints', [2, 4])
def test_stiffness_derivatives_match_finite_differences(n_joints):
    arm = PlanarArm(np.full(n_joints, 0.1))
    for q, k in random_configurations(n_joints, 10, seed=30 + n_joints):
        stiffness, d_dq, d_dk = arm.stiffness_derivatives(q, k)
        num_q = central_difference(lambda v: arm.cartesian_stiffness(v, k), q, h=1e-7)
        num_k = central_difference(lambda v: arm.cartesian_stiffness(q, v), k, h=1e-7)
        scale = np.max(np.abs(stiffness))
        np.testing.assert_allclose(d_dq, num_q, rtol=1e-5, atol=1e-6 * scale)
        np.testing.assert_allclose(d_dk, num_k, rtol=1e-5, atol=1e-6 * scale)


# -- input validation ----------------------------------------------------------------------

@pytest.mark.parametrize('method', ['fk', 'jacobian', 'orientation', 'joint_positions'])
@pytest.mark.parametrize('q', [[0.1, 0.2, 0.3], [0.1, 0.2, 0.3, 0.4, 0.5],
                               [0.1, float('nan'), 0.3, 0.4], [[0.1, 0.2, 0.3, 0.4]]])
def test_bad_joint_positions_are_refused(method, q):
    arm = PlanarArm(ARTICLE_ARM)
    with pytest.raises(ValueError, match='q must'):
        getattr(arm, method)(q)


@pytest.mark.parametrize('k', [[5.0, 5.0, 5.0], [5.0, 0.0, 5.0, 5.0], [5.0, -1.0, 5.0, 5.0],
                               [5.0, float('inf'), 5.0, 5.0]])
def test_bad_joint_stiffnesses_are_refused(k):
    arm = PlanarArm(ARTICLE_ARM)
    q = [0.1, 0.2, 0.3, 0.4]
    for method in (arm.cartesian_stiffness, arm.cartesian_compliance,
                   arm.compliance_derivatives, arm.stiffness_derivatives):
        with pytest.raises(ValueError, match='k must'):
            method(q, k)


def test_non_numeric_input_is_a_type_error():
    arm = PlanarArm(ARTICLE_ARM)
    with pytest.raises(TypeError, match='q must'):
        arm.fk(['a', 'b', 'c', 'd'])
    with pytest.raises(ValueError, match='position'):
        arm.in_workspace((0.1, float('nan')))


# -- public helpers other modules use ---------------------------------------------------------

def test_forward_kinematics_is_fk_and_jacobian_without_checks():
    arm = PlanarArm(ARTICLE_ARM)
    q = np.array([0.3, -0.2, 0.9, 0.1])
    position, jac = forward_kinematics(np.array(ARTICLE_ARM), q)
    # Closed form of eq. 7: x = sum l cos(phi_i), y = sum l sin(phi_i), phi the joint sums.
    phi = np.cumsum(q)
    np.testing.assert_allclose(position, [0.1 * np.cos(phi).sum(), 0.1 * np.sin(phi).sum()],
                               rtol=1e-14)
    np.testing.assert_allclose(position, arm.fk(q), rtol=1e-14)
    np.testing.assert_array_equal(jac, arm.jacobian(q))


def test_compliance_ratio_is_the_eigenvalue_ratio_and_zero_when_stretched():
    arm = PlanarArm(ARTICLE_ARM)
    for q, k in random_configurations(4, 20, seed=5):
        eigenvalues = np.linalg.eigvalsh(arm.cartesian_compliance(q, k))
        assert arm.compliance_ratio(q, k) == pytest.approx(eigenvalues[0] / eigenvalues[1],
                                                           rel=1e-6, abs=1e-15)
    assert arm.compliance_ratio(np.zeros(4), np.full(4, 5.0)) == 0.0
    with pytest.raises(ValueError, match='q'):
        arm.compliance_ratio([0.0, 0.0], np.full(4, 5.0))
