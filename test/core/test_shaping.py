"""
Tests of vsa_ros.core.shaping (method.md eq. 6, 11-15, Tables 1 and 2).

Every solution is checked independently of the solver: its position and stiffness are recomputed
with PlanarArm (eq. 7-10) and the eq. 13 norm is evaluated here from its definition.

"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vsa_ros.core import shaping
from vsa_ros.core.kinematics import PlanarArm, SingularConfigurationError
from vsa_ros.core.shaping import shape_stiffness, shape_trajectory, ShapingResult

ARM = PlanarArm([0.1, 0.1, 0.1, 0.1])
K0 = [5.0] * 4

# method.md Tables 1 and 2: name, target position [m], q0 [rad], (kx, ky) [N/m], (A, B),
# the article's norm (13). Table 1 shapes Y only (A = 0): its kx is ignored, any positive value.
_TABLES = Path(__file__).parents[1] / 'data' / 'article_tables.json'
TABLE_CASES = [tuple(tuple(v) if isinstance(v, list) else v for v in case)
               for case in json.loads(_TABLES.read_text())['cases']]
# Starts used per case. A single local solve from the article's q0 reaches every case but T2-1,
# where SLSQP from that q0 stops in a local minimum with two joint stiffnesses on their bounds
# (norm ~1.9 N/m, the local-minimum trap the article describes); the multi-start default finds
# an exact solution there.
SINGLE_START_CASES = {'T1-1', 'T1-2', 'T1-3', 'T1-4', 'T2-2', 'T2-3', 'T2-4'}


def eq13_norm(stiffness, target, weights, coupling_weight=0.0):
    """Eq. 13 from its definition (plus the coupling term for a full target)."""
    err = np.asarray(target) - stiffness
    return math.sqrt(weights[0] * err[0, 0] ** 2 + weights[1] * err[1, 1] ** 2
                     + 2.0 * coupling_weight * err[0, 1] ** 2)


def check_solution(result, arm, position, target, weights, coupling_weight=0.0):
    """Recompute position, stiffness and norm from (q, k); return (position error, norm)."""
    assert np.all(result.q >= arm.joint_limits[:, 0])
    assert np.all(result.q <= arm.joint_limits[:, 1])
    assert np.all(result.k >= arm.stiffness_limits[:, 0])
    assert np.all(result.k <= arm.stiffness_limits[:, 1])
    achieved = arm.fk(result.q)
    stiffness = arm.cartesian_stiffness(result.q, result.k)
    np.testing.assert_allclose(result.position, achieved, atol=1e-15)
    np.testing.assert_allclose(result.stiffness, stiffness, rtol=1e-9)
    error = float(np.linalg.norm(achieved - np.asarray(position)))
    full_target = np.diag(target) if np.shape(target) == (2,) else np.asarray(target)
    norm = eq13_norm(stiffness, full_target, weights, coupling_weight)
    assert result.norm == pytest.approx(norm, rel=1e-6, abs=1e-12)
    assert result.objective == result.norm
    assert result.position_error == pytest.approx(error, abs=1e-15)
    return error, norm


def random_reachable_targets(count, seed):
    """Targets known to be reachable: the FK and (k11, k22) of random (q, k) within bounds."""
    rng = np.random.default_rng(seed)
    targets = []
    while len(targets) < count:
        q = rng.uniform(-math.pi, math.pi, 4)
        k = rng.uniform(0.5, 13.0, 4)
        try:
            stiffness = ARM.cartesian_stiffness(q, k)
        except SingularConfigurationError:
            continue
        targets.append((ARM.fk(q), np.array([stiffness[0, 0], stiffness[1, 1]]), q, k))
    return targets


# -- analytic gradients --------------------------------------------------------------------

@pytest.mark.parametrize('target, weights', [
    (np.diag([60.0, 350.0]), (1.0, 1.0, 0.0)),
    (np.diag([1.0, 235.0]), (0.0, 1.0, 0.0)),
    (np.diag([500.0, 1.0]), (2.0, 0.0, 0.0)),
    (np.array([[120.0, -40.0], [-40.0, 300.0]]), (1.0, 0.5, 1.5)),
])
def test_objective_and_constraint_gradients_match_finite_differences(target, weights):
    rng = np.random.default_rng(7)
    problem = shaping._Problem(ARM, np.array([0.1, 0.25]), target, np.array(weights))
    h = 1e-7
    for _ in range(20):
        x = np.concatenate((rng.uniform(-3.0, 3.0, 4), rng.uniform(0.5, 13.0, 4)))
        grad = problem.grad(x)
        con_jac = problem.con_jac(x)
        num_grad = np.empty(8)
        num_con = np.empty((2, 8))
        for i in range(8):
            step = np.zeros(8)
            step[i] = h
            num_grad[i] = (problem.fun(x + step) - problem.fun(x - step)) / (2 * h)
            num_con[:, i] = (problem.con(x + step) - problem.con(x - step)) / (2 * h)
        np.testing.assert_allclose(grad, num_grad, rtol=1e-5,
                                   atol=1e-7 * max(1.0, np.max(np.abs(num_grad))))
        np.testing.assert_allclose(con_jac, num_con, atol=1e-8)
        # The objective the solver minimises is the scaled square of eq. 13.
        stiffness = ARM.cartesian_stiffness(x[:4], x[4:])
        expected = eq13_norm(stiffness, target, weights, weights[2]) ** 2 * problem.f_scale
        assert problem.fun(x) == pytest.approx(expected, rel=1e-9)


# -- the article's tables ------------------------------------------------------------------

@pytest.mark.parametrize('case', TABLE_CASES, ids=[c[0] for c in TABLE_CASES])
def test_article_tables_from_their_q0(case):
    name, position, q0, target, weights, article_norm = case
    options = {'n_starts': 1} if name in SINGLE_START_CASES else {}
    result = shape_stiffness(ARM, position, target, weights, q0=q0, k0=K0, **options)
    assert result.success, result.message
    assert result.status == 'ok'
    error, norm = check_solution(result, ARM, position, target, weights)
    assert error <= 1e-6
    assert norm <= article_norm
    if name in SINGLE_START_CASES:
        assert result.n_starts == 1


def test_one_axis_shaping_leaves_the_other_axis_free():
    # Table 1 style, Y only: the same position and ky with two very different kx "targets"
    # lead to the same solution, because A = 0 removes kx from eq. 13.
    position, q0 = (0.0241, 0.3564), (1.1472, 1.1272, -0.2472, 0.7154)
    first = shape_stiffness(ARM, position, (1.0, 235.0), (0, 1), q0=q0, k0=K0, n_starts=1)
    second = shape_stiffness(ARM, position, (999.0, 235.0), (0, 1), q0=q0, k0=K0, n_starts=1)
    np.testing.assert_array_equal(first.q, second.q)
    assert first.stiffness[1, 1] == pytest.approx(235.0, abs=1e-6)
    # X only.
    result = shape_stiffness(ARM, position, (40.0, 1.0), (1, 0), q0=q0, k0=K0)
    assert result.success
    assert ARM.cartesian_stiffness(result.q, result.k)[0, 0] == pytest.approx(40.0, abs=1e-6)


def test_a_zero_weight_axis_target_is_ignored_even_zero_or_negative():
    # The weight-0 rule lives in shape_stiffness: kx = 0 (a message's default) or < 0 with
    # A = 0 solves exactly as a positive kx does; with A > 0 the same kx is refused.
    position, q0 = (0.0241, 0.3564), (1.1472, 1.1272, -0.2472, 0.7154)
    reference = shape_stiffness(ARM, position, (1.0, 235.0), (0, 1), q0=q0, k0=K0, n_starts=1)
    assert reference.success
    for kx in (0.0, -50.0):
        result = shape_stiffness(ARM, position, (kx, 235.0), (0, 1), q0=q0, k0=K0, n_starts=1)
        np.testing.assert_array_equal(result.q, reference.q)
        np.testing.assert_array_equal(result.k, reference.k)
        assert result.norm == reference.norm
        with pytest.raises(ValueError, match='weight > 0'):
            shape_stiffness(ARM, position, (kx, 235.0), (1, 1), q0=q0, k0=K0, n_starts=1)
    with pytest.raises(ValueError, match='target_stiffness must be finite'):
        shape_stiffness(ARM, position, (float('nan'), 235.0), (0, 1), q0=q0, k0=K0)


def test_a_zero_weight_diagonal_of_a_full_target_is_ignored():
    # Full target with B = 0: ky = 0 is not checked (the matrix is not positive definite, but
    # only k11 and k12 are shaped, and any k12 is consistent with a free k22).
    position = (0.1, 0.25)
    target = [[77.0, 20.0], [20.0, 0.0]]
    result = shape_stiffness(ARM, position, target, (1.0, 0.0, 1.0), q0=[0.5] * 4)
    assert result.success, result.message
    stiffness = ARM.cartesian_stiffness(result.q, result.k)
    np.testing.assert_allclose([stiffness[0, 0], stiffness[0, 1]], [77.0, 20.0], atol=1e-5)
    with pytest.raises(ValueError, match='positive'):
        shape_stiffness(ARM, position, target, (1.0, 1.0, 1.0), q0=[0.5] * 4)
    trajectory = shape_trajectory(ARM, [position], [[[-5.0, 0.0], [0.0, 300.0]]], (0.0, 1.0))
    assert trajectory.points[0].target_stiffness[0, 0] == -5.0
    with pytest.raises(ValueError, match=r'stiffnesses\[0\]'):
        shape_trajectory(ARM, [position], [[[-5.0, 0.0], [0.0, 300.0]]], (1.0, 1.0))


# -- random reachable targets --------------------------------------------------------------

@pytest.mark.slow  # ~4 s of CPU; more on a loaded machine
def test_random_reachable_targets_are_solved_from_one_fixed_start():
    targets = random_reachable_targets(200, seed=2024)
    q0 = np.full(4, 0.5)
    solved = 0
    for position, target, _, _ in targets:
        result = shape_stiffness(ARM, position, target, q0=q0, k0=K0)
        error, norm = check_solution(result, ARM, position, target, (1.0, 1.0))
        solved += error <= 1e-6 and norm <= 1e-3
        if result.success:
            assert error <= 1e-6 and norm <= 1e-6
    assert solved >= 198, f'{solved}/200 solved'


# -- unreachable targets -------------------------------------------------------------------

@pytest.mark.parametrize('arm, position', [
    (ARM, (0.3, 0.3)),
    (ARM, (0.0, -0.41)),
    (PlanarArm([0.3, 0.1, 0.05]), (0.1, 0.0)),
])
def test_positions_outside_the_workspace_are_refused_without_solving(arm, position):
    result = shape_stiffness(arm, position, (100.0, 100.0), q0=[0.5] * arm.n_joints)
    assert not result.success
    assert result.status == 'outside_workspace'
    assert 'outside the workspace' in result.message
    assert result.n_starts == 0
    assert result.n_iterations == 0
    assert result.position_error == pytest.approx(
        np.linalg.norm(arm.fk([0.5] * arm.n_joints) - np.array(position)))


def test_position_blocked_by_joint_limits_is_reported_as_position_unreachable():
    # Inside the annulus but not reachable with every joint within +-0.2 rad.
    arm = PlanarArm([0.1] * 4, joint_limits=[(-0.2, 0.2)] * 4)
    result = shape_stiffness(arm, (0.0, 0.3), (100.0, 100.0), q0=[0.1] * 4, n_starts=3)
    assert not result.success
    assert result.status == 'position_unreachable'
    assert 'position not reachable' in result.message
    assert result.position_error > 0.1
    assert result.n_starts == 3


@pytest.mark.parametrize('target', [(0.01, 0.01), (1e5, 1e5)])
def test_impossible_stiffness_is_reported_with_the_best_solution(target):
    # Joint stiffness bounds make K_c >= 0.5 (J J^T)^-1 and <= 13 (J J^T)^-1: with |J| < 0.4 m
    # no configuration is as soft as 0.01 N/m, and both axes cannot be 1e5 N/m at once
    # (that needs J J^T small in every direction).
    result = shape_stiffness(ARM, (0.15, 0.2), target, q0=[0.5] * 4, n_starts=3)
    assert not result.success
    assert result.status == 'stiffness_unreachable'
    assert 'stiffness not achievable' in result.message
    error, norm = check_solution(result, ARM, (0.15, 0.2), target, (1.0, 1.0))
    assert error <= 1e-6
    assert norm > 1.0
    assert result.n_starts == 3


# -- full 2x2 target (coupling) ------------------------------------------------------------

def test_full_matrix_target_matches_the_coupling_term():
    q_true = np.array([1.2, -0.7, 0.9, 0.4])
    k_true = np.array([6.0, 2.0, 9.0, 1.5])
    position = ARM.fk(q_true)
    target = ARM.cartesian_stiffness(q_true, k_true)
    assert abs(target[0, 1]) > 10.0
    result = shape_stiffness(ARM, position, target, q0=[0.5] * 4, k0=K0)
    assert result.success, result.message
    error, norm = check_solution(result, ARM, position, target, (1.0, 1.0), coupling_weight=1.0)
    assert error <= 1e-6
    np.testing.assert_allclose(ARM.cartesian_stiffness(result.q, result.k), target, atol=1e-5)
    # The article's diagonal objective leaves k12 free: from the same start it lands elsewhere.
    diagonal = shape_stiffness(ARM, position, np.diag(target), q0=[0.5] * 4, k0=K0)
    assert diagonal.success
    assert abs(diagonal.stiffness[0, 1] - target[0, 1]) > 1e-2


def test_full_matrix_coupling_weight_can_be_given():
    q_true, k_true = np.array([0.4, 1.1, -0.9, 1.3]), np.array([3.0, 5.0, 8.0, 2.0])
    position, target = ARM.fk(q_true), ARM.cartesian_stiffness(q_true, k_true)
    result = shape_stiffness(ARM, position, target, weights=(1.0, 1.0, 4.0), q0=[0.5] * 4)
    assert result.success, result.message
    np.testing.assert_array_equal(result.weights, [1.0, 1.0, 4.0])
    _, norm = check_solution(result, ARM, position, target, (1.0, 1.0), coupling_weight=4.0)
    assert norm <= 1e-6


# -- starts, determinism, timing ----------------------------------------------------------

def test_warm_start_at_a_solution_stays_there():
    q_true = np.array([0.9, 0.3, -0.5, 0.8])
    k_true = np.array([4.0, 8.0, 3.0, 6.0])
    stiffness = ARM.cartesian_stiffness(q_true, k_true)
    target = (stiffness[0, 0], stiffness[1, 1])
    result = shape_stiffness(ARM, ARM.fk(q_true), target, q0=q_true, k0=k_true, n_starts=1)
    assert result.success
    assert result.n_iterations <= 3
    np.testing.assert_allclose(result.q, q_true, atol=1e-6)
    np.testing.assert_allclose(result.k, k_true, atol=1e-6)


def test_singular_start_is_nudged_and_solved():
    result = shape_stiffness(ARM, (0.1, 0.25), (150.0, 300.0), q0=[0.0] * 4, k0=K0)
    assert result.success, result.message


def test_results_are_deterministic_and_the_clock_is_injectable():
    ticks = iter(np.arange(0.0, 1e3, 0.25))
    kwargs = {'weights': (1, 1), 'q0': [0.5] * 4, 'k0': K0, 'seed': 3}
    first = shape_stiffness(ARM, (0.0241, 0.3564), (60.0, 350.0), clock=lambda: next(ticks),
                            **kwargs)
    assert first.solve_time == 0.25
    second = shape_stiffness(ARM, (0.0241, 0.3564), (60.0, 350.0), **kwargs)
    np.testing.assert_array_equal(first.q, second.q)
    np.testing.assert_array_equal(first.k, second.k)
    assert first.n_starts == second.n_starts
    assert 0.0 < second.solve_time < 10.0


def test_result_converts_to_plain_types():
    result = shape_stiffness(ARM, (0.0241, 0.3564), (1.0, 235.0), (0, 1),
                             q0=(1.1472, 1.1272, -0.2472, 0.7154), n_starts=1)
    assert isinstance(result, ShapingResult)
    data = result.to_dict()
    assert data['success'] is True
    assert len(data['stiffness']) == 4 and all(type(v) is float for v in data['stiffness'])
    assert data['stiffness'][1] == data['stiffness'][2]
    assert type(data['n_starts']) is int and type(data['message']) is str
    assert data['target_stiffness'] == [1.0, 0.0, 0.0, 235.0]


# -- input validation ----------------------------------------------------------------------

@pytest.mark.parametrize('kwargs, error, match', [
    ({'target_position': (float('nan'), 0.2)}, ValueError, 'target_position'),
    ({'target_position': (0.1, 0.2, 0.0)}, ValueError, 'target_position'),
    ({'target_stiffness': (float('nan'), 100.0)}, ValueError, 'target_stiffness'),
    ({'target_stiffness': (0.0, 100.0)}, ValueError, 'target_stiffness'),
    ({'target_stiffness': (-5.0, 100.0)}, ValueError, 'target_stiffness'),
    ({'target_stiffness': (1.0, 2.0, 3.0)}, ValueError, 'target_stiffness'),
    ({'target_stiffness': [[100.0, 10.0], [20.0, 100.0]]}, ValueError, 'target_stiffness'),
    ({'target_stiffness': [[100.0, 200.0], [200.0, 100.0]]}, ValueError, 'target_stiffness'),
    ({'target_stiffness': [[100.0, float('inf')], [0.0, 100.0]]}, ValueError,
     'target_stiffness'),
    ({'weights': (-1.0, 1.0)}, ValueError, 'weights'),
    ({'weights': (0.0, 0.0)}, ValueError, 'weights'),
    ({'weights': (1.0, 1.0, 1.0)}, ValueError, 'weights'),
    ({'weights': (1.0, float('nan'))}, ValueError, 'weights'),
    ({'q0': (0.1, 0.2)}, ValueError, 'q0'),
    ({'q0': (0.1, 0.2, float('nan'), 0.3)}, ValueError, 'q0'),
    ({'k0': (5.0, 5.0, -5.0, 5.0)}, ValueError, 'k0'),
    ({'n_starts': 0}, ValueError, 'n_starts'),
    ({'position_tol': -1.0}, ValueError, 'position_tol'),
    ({'objective_tol': float('nan')}, ValueError, 'objective_tol'),
    ({'tolerance': 1e-3}, TypeError, 'tolerance'),
    ({'seed': 'abc'}, ValueError, 'seed'),
    ({'maxiter': 0}, ValueError, 'maxiter'),
    ({'clock': 3.0}, TypeError, 'clock'),
    ({'time_budget': 0.0}, ValueError, 'time_budget'),
    ({'time_budget': float('nan')}, ValueError, 'time_budget'),
    ({'should_stop': 1}, TypeError, 'should_stop'),
])
def test_bad_input_names_the_argument(kwargs, error, match):
    call = {'target_position': (0.1, 0.2), 'target_stiffness': (100.0, 100.0)}
    call.update(kwargs)
    with pytest.raises(error, match=match):
        shape_stiffness(ARM, **call)


def test_arm_must_be_a_planar_arm_with_two_joints():
    with pytest.raises(TypeError, match='arm'):
        shape_stiffness([0.1, 0.1], (0.1, 0.1), (10.0, 10.0))
    with pytest.raises(ValueError, match='arm'):
        shape_stiffness(PlanarArm([0.2]), (0.1, 0.1), (10.0, 10.0))


def test_q0_slightly_outside_the_limits_is_clipped():
    arm = PlanarArm([0.1] * 4, joint_limits=[(-1.0, 1.0)] * 4)
    result = shape_stiffness(arm, (0.2, 0.2), (100.0, 200.0), q0=[1.0 + 1e-9, 0.5, 0.5, 0.5])
    assert result.success
    assert np.all(np.abs(result.q) <= 1.0)


# -- trajectories --------------------------------------------------------------------------

def path(n_points):
    s = np.linspace(0.0, 1.0, n_points)
    positions = np.column_stack((0.0241 + 0.12 * s, 0.3564 - 0.15 * s))
    stiffnesses = np.column_stack((60.0 + 140.0 * s, 350.0 - 150.0 * s))
    return positions, stiffnesses


def test_trajectory_is_solved_with_continuous_joints():
    positions, stiffnesses = path(60)
    first = shape_stiffness(ARM, positions[0], stiffnesses[0],
                            q0=(1.1472, 1.1272, -0.2472, 0.7154), k0=K0)
    assert first.success
    result = shape_trajectory(ARM, positions, stiffnesses, q0=first.q, k0=first.k)
    assert len(result) == 60
    assert result.success and result.n_failed == 0
    for point, position, target in zip(result, positions, stiffnesses):
        error, norm = check_solution(point, ARM, position, target, (1.0, 1.0))
        assert error <= 1e-6 and norm <= 1e-6
    # Consecutive targets are 3.3 mm and a few N/m apart; the joints must move comparably
    # little (a branch flip would move some joint by ~1 rad).
    steps = np.max(np.abs(np.diff(np.vstack((first.q, result.q)), axis=0)), axis=1)
    assert np.max(steps) < 0.1
    assert result.max_joint_step == pytest.approx(np.max(steps))
    np.testing.assert_array_equal(result.q, np.array([p.q for p in result]))


def test_trajectory_full_matrix_targets():
    q_path = np.linspace([1.0, -0.6, 0.8, 0.4], [1.3, -0.3, 0.6, 0.7], 15)
    k_path = np.linspace([6.0, 2.0, 9.0, 1.5], [4.0, 3.0, 7.0, 2.5], 15)
    positions = np.array([ARM.fk(q) for q in q_path])
    stiffnesses = np.array([ARM.cartesian_stiffness(q, k) for q, k in zip(q_path, k_path)])
    result = shape_trajectory(ARM, positions, stiffnesses, q0=q_path[0], k0=k_path[0])
    assert result.success
    for point, target in zip(result, stiffnesses):
        np.testing.assert_allclose(point.stiffness, target, atol=1e-5)


def test_trajectory_reports_unreachable_points_and_continues():
    positions = np.array([[0.1, 0.25], [0.5, 0.0], [0.11, 0.25]])
    stiffnesses = np.array([[100.0, 200.0], [100.0, 200.0], [100.0, 200.0]])
    result = shape_trajectory(ARM, positions, stiffnesses, q0=[0.5] * 4)
    assert [p.status for p in result] == ['ok', 'outside_workspace', 'ok']
    assert not result.success and result.n_failed == 1


@pytest.mark.parametrize('positions, stiffnesses, match', [
    (np.zeros((3, 3)), np.ones((3, 2)), 'positions'),
    (np.full((2, 2), 0.1), np.ones((3, 2)), 'stiffnesses'),
    (np.full((2, 2), 0.1), [[1.0, 2.0], [1.0, float('nan')]], 'stiffnesses'),
    (np.full((2, 2), 0.1), [[1.0, 2.0], [1.0, -2.0]], r'stiffnesses\[1\]'),
])
def test_trajectory_bad_input_names_the_argument(positions, stiffnesses, match):
    with pytest.raises(ValueError, match=match):
        shape_trajectory(ARM, positions, stiffnesses)


def test_trajectory_branch_guard_tries_more_starts_and_keeps_the_nearest():
    # With a joint-step threshold below the path's natural step, every warm solution counts as
    # a possible flip: more starts run, and the kept solution is still a continuous one
    # (a solution on another branch is never the nearest to the previous point).
    positions, stiffnesses = path(60)
    positions, stiffnesses = positions[:6], stiffnesses[:6]
    first = shape_stiffness(ARM, positions[0], stiffnesses[0],
                            q0=(1.1472, 1.1272, -0.2472, 0.7154), k0=K0)
    guarded = shape_trajectory(ARM, positions, stiffnesses, q0=first.q, k0=first.k,
                               max_joint_step=1e-4, n_starts=6)
    plain = shape_trajectory(ARM, positions, stiffnesses, q0=first.q, k0=first.k)
    assert guarded.success and plain.success
    # The first target is already met by the start (no step, no search).
    assert guarded[0].n_starts == 1 and guarded[0].n_iterations == 0
    assert all(p.n_starts == 6 for p in guarded[1:])
    assert all(p.n_starts == 1 for p in plain)
    assert guarded.max_joint_step < 0.05 and plain.max_joint_step < 0.05


@pytest.mark.parametrize('lengths', [[0.2, 0.15], [0.2, 0.15, 0.1], [0.08] * 6])
def test_other_arms_reach_targets_made_from_their_own_configurations(lengths):
    arm = PlanarArm(lengths)
    n = arm.n_joints
    rng = np.random.default_rng(n)
    for _ in range(5):
        q = rng.uniform(-2.5, 2.5, n)
        k = rng.uniform(1.0, 12.0, n)
        position, stiffness = arm.fk(q), arm.cartesian_stiffness(q, k)
        target = (stiffness[0, 0], stiffness[1, 1])
        result = shape_stiffness(arm, position, target, q0=np.full(n, 0.5))
        assert result.success, result.message
        error, norm = check_solution(result, arm, position, target, (1.0, 1.0))
        assert error <= 1e-6 and norm <= 1e-6


def test_target_on_the_workspace_boundary_reports_the_stiffness_as_unreachable():
    # |p| = sum of the links: only the stretched (singular) arm reaches it, and there K_c is
    # infinite along the arm, so the position is reachable but no finite stiffness target is.
    result = shape_stiffness(ARM, (0.4, 0.0), (100.0, 100.0), q0=[0.5] * 4, n_starts=2)
    assert not result.success
    assert result.status == 'stiffness_unreachable'
    assert 'position is reachable' in result.message
    assert np.linalg.norm(ARM.fk(result.q) - [0.4, 0.0]) <= 1e-6
    assert result.position_error <= 1e-6
    assert result.norm > 1e3


# -- time budget (issue 15: one request must not hold the solver for ever) -------------------

class TickingClock:
    """A clock that advances a fixed step on every reading: the solve's time is its calls."""

    def __init__(self, step):
        self.step = step
        self.now = 0.0
        self.readings = 0

    def __call__(self):
        self.readings += 1
        self.now += self.step
        return self.now


def test_time_budget_stops_an_unreachable_search_with_the_best_found():
    # (0.01, 0.01) N/m is out of reach (see above), so without a budget every start runs.
    clock = TickingClock(1e-3)
    result = shape_stiffness(ARM, (0.15, 0.2), (0.01, 0.01), q0=[0.5] * 4, n_starts=1000,
                             time_budget=0.05, clock=clock)
    assert result.status == 'time_budget'
    assert not result.success
    assert 'time budget of 0.05 s ran out' in result.message
    assert 1 <= result.n_starts < 1000
    # About 50 readings fit in the budget; the search stopped within a few of them.
    assert clock.readings < 80
    error, norm = check_solution(result, ARM, (0.15, 0.2), (0.01, 0.01), (1.0, 1.0))
    assert f'norm {norm:.6g} N/m' in result.message


def test_best_found_is_the_best_of_the_starts_run_before_the_budget():
    # The budgeted search's answer equals the unbudgeted search over the same starts.
    clock = TickingClock(1e-3)
    cut = shape_stiffness(ARM, (0.15, 0.2), (0.01, 0.01), q0=[0.5] * 4, n_starts=1000,
                          time_budget=0.2, clock=clock)
    assert cut.status == 'time_budget' and cut.n_starts >= 3
    full = shape_stiffness(ARM, (0.15, 0.2), (0.01, 0.01), q0=[0.5] * 4,
                           n_starts=cut.n_starts - 1)
    assert cut.norm <= full.norm + 1e-12


def test_should_stop_ends_the_solve_at_once():
    polls = []

    def should_stop():
        polls.append(1)
        return len(polls) > 3

    result = shape_stiffness(ARM, (0.15, 0.2), (0.01, 0.01), q0=[0.5] * 4, n_starts=1000,
                             should_stop=should_stop)
    assert result.status == 'time_budget'
    assert 'the solve was stopped' in result.message
    assert result.n_starts == 1 and len(polls) == 4


def test_a_budget_does_not_change_a_reachable_solve():
    position, target = (0.15, 0.2), (300.0, 200.0)
    plain = shape_stiffness(ARM, position, target, q0=[0.5] * 4)
    budgeted = shape_stiffness(ARM, position, target, q0=[0.5] * 4, time_budget=60.0)
    assert plain.status == budgeted.status == 'ok'
    np.testing.assert_array_equal(plain.q, budgeted.q)


# -- the multi-start keeps its best failed start (issue 15 test gap) ---------------------------

def test_more_starts_never_give_a_worse_unreachable_stiffness():
    # The starts of n_starts = k are the first k of n_starts = k + 1 (same seed): the best of
    # more starts is at least as good, and equal to the best single start among them.
    norms = [shape_stiffness(ARM, (0.15, 0.2), (0.01, 0.01), q0=[0.5] * 4, n_starts=k).norm
             for k in range(1, 7)]
    assert all(later <= earlier + 1e-12 for earlier, later in zip(norms, norms[1:]))
    assert norms[-1] < norms[0]     # some later start did better than the first


def test_more_starts_never_give_a_worse_unreachable_position():
    arm = PlanarArm([0.1] * 4, joint_limits=[(-0.2, 0.2)] * 4)
    errors = [shape_stiffness(arm, (0.0, 0.3), (100.0, 100.0), q0=[0.1] * 4,
                              n_starts=k).position_error for k in range(1, 7)]
    assert all(later <= earlier + 1e-12 for earlier, later in zip(errors, errors[1:]))
