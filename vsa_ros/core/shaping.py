"""
Cartesian stiffness shaping by SLSQP (method.md eq. 6, 11-15).

Find joint positions q and joint stiffnesses k that put the end effector (EE) of a `PlanarArm` at
a desired point with a desired Cartesian stiffness. The decision vector is omega = (q, k) (eq. 6);
the objective is eq. 13 and the EE position is an equality constraint (eq. 14-15); joint limits and
joint stiffness limits are bounds.

Beyond the article:

- analytic gradients of the objective and of the constraint (without them SLSQP falls back to
  finite differences), which makes a solve several times faster and converge much tighter;
- a full 2x2 target, which also shapes the coupling k_c12 the article leaves free;
- multi-start (deterministic seeds, early stop), since SLSQP only finds a local minimum;
- an explicit report of what is unreachable (the position or the stiffness at that position);
- `shape_trajectory`: a sequence of targets solved with warm starts so the joints move
  continuously along the path.

Tolerances: `success` is true only when the position error is <= `position_tol` (default 1e-6 m)
and the eq. 13 norm is <= `objective_tol` (default 1e-6 N/m). A reachable target has a manifold
of exact solutions (2N unknowns for 3-5 equations), so the local solver reaches the norm at
rounding level when it converges; 1e-6 N/m is ~1e-8 of typical targets (tens to thousands of
N/m), well above rounding, and below every norm the article reports (>= 6.7e-6 N/m).

"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import math
import time

import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize

from vsa_ros.core.kinematics import forward_kinematics, PlanarArm
from vsa_ros.core.validators import finite_array

__all__ = ['ShapingResult', 'TrajectoryResult', 'shape_stiffness', 'shape_trajectory']

FloatArray = npt.NDArray[np.float64]

#: Initial joint stiffness when k0 is not given [N*m/rad] (method.md, the article's value).
DEFAULT_INITIAL_STIFFNESS = 5.0
#: Joint position used for every joint when q0 is not given [rad]: a folded, non-singular pose.
DEFAULT_INITIAL_POSITION = 0.5

_DEFAULT_OPTIONS = {
    'n_starts': 20,
    'seed': 0,
    'position_tol': 1e-6,
    'objective_tol': 1e-6,
    'maxiter': 100,
    'ftol': 1e-16,
    'max_joint_step': 0.5,
    'clock': time.perf_counter,
    'time_budget': math.inf,
    'should_stop': None,
}

# A local solve stops once position error and norm are below this fraction of their
# tolerances, so the result has margin over them.
_STOP_MARGIN = 1e-2

# Statuses (also the words a service response can carry).
STATUS_OK = 'ok'
STATUS_OUTSIDE_WORKSPACE = 'outside_workspace'
STATUS_POSITION_UNREACHABLE = 'position_unreachable'
STATUS_STIFFNESS_UNREACHABLE = 'stiffness_unreachable'
#: The time budget ran out (or ``should_stop`` said so) before a start succeeded: the result is
#: the best solution found until then.
STATUS_TIME_BUDGET = 'time_budget'


@dataclass
class ShapingResult:
    """
    Outcome of one stiffness shaping solve (like scipy's OptimizeResult, never an exception).

    Attributes
    ----------
    q : ndarray, shape (n_joints,)
        Joint positions of the best solution [rad].
    k : ndarray, shape (n_joints,)
        Joint stiffnesses of the best solution [N*m/rad].
    position : ndarray, shape (2,)
        EE position FK(q) (eq. 7-8) [m].
    stiffness : ndarray, shape (2, 2)
        EE Cartesian stiffness K_c(q, k) (eq. 10) [N/m]; NaN if q is singular.
    norm : float
        Eq. 13 at the solution [N/m] (with the coupling term for a full 2x2 target).
    success : bool
        Position error <= position_tol and norm <= objective_tol.
    message : str
        What was reached, or which part of the target is unreachable.
    status : str
        'ok', 'outside_workspace', 'position_unreachable', 'stiffness_unreachable' or
        'time_budget' (stopped by the time budget or ``should_stop``: the best found so far).
    n_starts : int
        Local solves run (0 when the workspace check rejected the target).
    solve_time : float
        Wall time of the whole call [s], from the injectable `clock` option.
    position_error : float
        |FK(q) - target_position| [m].
    n_iterations : int
        SLSQP iterations summed over all starts.
    objective : float
        The objective f(omega) of eq. 13 at the solution [N/m], equal to `norm` (the name the
        ShapeStiffness service uses). The solver internally minimises its square.
    target_position : ndarray, shape (2,)
        Requested (x, y) [m].
    target_stiffness : ndarray, shape (2, 2)
        Requested K_c [N/m] (diagonal for an (kx, ky) request).
    weights : ndarray, shape (3,)
        (A, B, C) of eq. 13; C weighs the coupling term (0 for a diagonal request).

    """

    q: FloatArray
    k: FloatArray
    position: FloatArray
    stiffness: FloatArray
    norm: float
    success: bool
    message: str
    status: str
    n_starts: int
    solve_time: float
    position_error: float
    n_iterations: int
    objective: float
    target_position: FloatArray = field(default_factory=lambda: np.full(2, np.nan))
    target_stiffness: FloatArray = field(default_factory=lambda: np.full((2, 2), np.nan))
    weights: FloatArray = field(default_factory=lambda: np.zeros(3))

    def to_dict(self) -> dict[str, object]:
        """
        Return the result as plain Python types (lists, floats, bool, str, int).

        Matrices are row-major flat lists of 4 values, ready for a service response.

        """
        return {
            'q': [float(v) for v in self.q],
            'k': [float(v) for v in self.k],
            'position': [float(v) for v in self.position],
            'stiffness': [float(v) for v in np.ravel(self.stiffness)],
            'norm': float(self.norm),
            'success': bool(self.success),
            'message': str(self.message),
            'status': str(self.status),
            'n_starts': int(self.n_starts),
            'solve_time': float(self.solve_time),
            'position_error': float(self.position_error),
            'n_iterations': int(self.n_iterations),
            'objective': float(self.objective),
            'target_position': [float(v) for v in self.target_position],
            'target_stiffness': [float(v) for v in np.ravel(self.target_stiffness)],
            'weights': [float(v) for v in self.weights],
        }


@dataclass
class TrajectoryResult:
    """
    Outcome of `shape_trajectory`: one `ShapingResult` per target, plus stacked arrays.

    Behaves as a sequence of the per-point results (len, indexing, iteration).

    Attributes
    ----------
    points : list of ShapingResult
        One result per target, in order.
    q : ndarray, shape (n_points, n_joints)
        Joint positions [rad].
    k : ndarray, shape (n_points, n_joints)
        Joint stiffnesses [N*m/rad].
    success : bool
        Every point succeeded.
    n_failed : int
        Points without success.
    max_joint_step : float
        Largest change of any joint between consecutive points (from q0 for the first) [rad].
    solve_time : float
        Wall time of the whole trajectory [s].

    """

    points: list[ShapingResult]
    q: FloatArray
    k: FloatArray
    success: bool
    n_failed: int
    max_joint_step: float
    solve_time: float

    def __len__(self) -> int:
        return len(self.points)

    def __getitem__(self, index: int) -> ShapingResult:
        return self.points[index]

    def __iter__(self):
        return iter(self.points)


# -- input validation ------------------------------------------------------------------------

def _target_position(value: object) -> FloatArray:
    return finite_array(value, 'target_position', (2,))


def _target_and_weights(target_value: object, weights_value: object,
                        name: str = 'target_stiffness') -> tuple[FloatArray, FloatArray]:
    """
    Return the target as a 2x2 matrix [N/m] and the weights (A, B, C) of eq. 13.

    An axis whose weight is 0 is not shaped, so its target entry is ignored (any finite value,
    e.g. a message's default 0); a full target's positive definiteness is then required of
    the shaped part only, since the ignored diagonal can take whatever value makes K_c
    positive definite.
    """
    array = finite_array(target_value, name)
    if array.shape not in ((2,), (2, 2)):
        raise ValueError(f'{name} must be (kx, ky), shape (2,), or a 2x2 matrix; '
                         f'got shape {array.shape}')
    full = array.shape == (2, 2)
    weights = _weights(weights_value, full)
    shaped = weights[:2] > 0.0
    diagonal = np.diag(array) if full else array
    if not np.all(diagonal[shaped] > 0.0):
        raise ValueError(f'{name} (kx, ky) must be positive [N/m] on an axis with a weight '
                         f'> 0, got {diagonal.tolist()} with weights {weights[:2].tolist()}')
    if not full:
        return np.diag(array), weights
    scale = float(np.max(np.abs(array)))
    if abs(array[0, 1] - array[1, 0]) > 1e-9 * scale:
        raise ValueError(f'{name} as a 2x2 matrix must be symmetric')
    array = 0.5 * (array + array.T)
    if np.all(shaped) and not array[0, 0] * array[1, 1] - array[0, 1] ** 2 > 0.0:
        raise ValueError(f'{name} as a 2x2 matrix must be positive definite [N/m]')
    return array, weights


def _weights(value: object, full: bool) -> FloatArray:
    array = finite_array(value, 'weights')
    if array.shape not in ((2,), (3,)):
        raise ValueError(f'weights must be (A, B) or (A, B, C); got shape {array.shape}')
    if not np.all(array >= 0.0) or not np.any(array > 0.0):
        raise ValueError('weights must be non-negative and not all zero')
    if array.shape == (2,):
        array = np.append(array, 1.0 if full else 0.0)
    elif not full and array[2] != 0.0:
        raise ValueError('weights: a coupling weight C needs a full 2x2 target_stiffness')
    if not np.any(array > 0.0):
        raise ValueError('weights must not all be zero')
    return array


def _options(options: dict[str, object]) -> dict[str, object]:
    unknown = set(options) - set(_DEFAULT_OPTIONS)
    if unknown:
        raise TypeError(f'unknown option(s): {", ".join(sorted(unknown))}; '
                        f'known: {", ".join(sorted(_DEFAULT_OPTIONS))}')
    merged = dict(_DEFAULT_OPTIONS)
    merged.update(options)
    n_starts = merged['n_starts']
    if isinstance(n_starts, bool) or not isinstance(n_starts, (int, np.integer)) or n_starts < 1:
        raise ValueError('n_starts must be an integer >= 1')
    for name in ('position_tol', 'objective_tol', 'ftol', 'max_joint_step'):
        value = merged[name]
        if not isinstance(value, (int, float, np.floating)) or not value > 0.0 \
                or not math.isfinite(value):
            raise ValueError(f'{name} must be a positive finite number')
    maxiter = merged['maxiter']
    if isinstance(maxiter, bool) or not isinstance(maxiter, (int, np.integer)) or maxiter < 1:
        raise ValueError('maxiter must be an integer >= 1')
    seed = merged['seed']
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError('seed must be a non-negative integer')
    if not callable(merged['clock']):
        raise TypeError('clock must be a callable returning seconds')
    budget = merged['time_budget']
    if isinstance(budget, bool) or not isinstance(budget, (int, float, np.floating)) \
            or not budget > 0.0:
        raise ValueError('time_budget must be a positive number of seconds (inf: no budget)')
    if merged['should_stop'] is not None and not callable(merged['should_stop']):
        raise TypeError('should_stop must be None or a callable returning bool')
    return merged


def _initial(arm: PlanarArm, q0: object, k0: object) -> tuple[FloatArray, FloatArray]:
    n = arm.n_joints
    if q0 is None:
        q = np.full(n, DEFAULT_INITIAL_POSITION)
    else:
        q = finite_array(q0, 'q0', (n,))
    if k0 is None:
        k = np.full(n, DEFAULT_INITIAL_STIFFNESS)
    else:
        k = finite_array(k0, 'k0', (n,))
        if not np.all(k > 0.0):
            raise ValueError('k0 must be positive [N*m/rad]')
    # A warm start from the measured configuration may sit a hair outside the limits (sensor
    # noise); SLSQP needs a start inside the bounds, so clip rather than refuse.
    q = np.clip(q, arm.joint_limits[:, 0], arm.joint_limits[:, 1])
    k = np.clip(k, arm.stiffness_limits[:, 0], arm.stiffness_limits[:, 1])
    return q, k


# -- the optimisation problem ----------------------------------------------------------------

class _Problem:
    """
    Objective and constraint of eq. 13-15 with analytic gradients, cached per decision vector.

    SLSQP asks for f and the constraint, then their gradients, at the same x: everything derived
    from FK, J and C is computed once per x. The arm has a handful of joints, so plain float
    arithmetic on lists is several times faster than numpy calls on length-4 arrays (each numpy
    call costs about a microsecond of overhead); this is the solver's inner loop.

    """

    def __init__(self, arm: PlanarArm, position: FloatArray, target: FloatArray,
                 weights: FloatArray) -> None:
        self.n = arm.n_joints
        self.lengths = [float(v) for v in arm.link_lengths]
        self.pairs = [(i, j) for i in range(self.n) for j in range(i + 1, self.n)]
        self.position = position
        self.px, self.py = float(position[0]), float(position[1])
        self.target = target
        self.t00, self.t01, self.t11 = float(target[0, 0]), float(target[0, 1]), \
            float(target[1, 1])
        self.a, self.b, self.c = (float(v) for v in weights)
        # The objective is scaled by the target's size and the constraint by the reach, so SLSQP
        # sees O(1) numbers whatever the units (its tolerances are absolute).
        self.f_scale = 1.0 / max(self.weighted_sq(target), 1.0)
        self.p_scale = 1.0 / arm.max_reach
        self.key = b''
        self.con_jac_out = np.zeros((2, 2 * self.n))

    def weighted_sq(self, err: FloatArray) -> float:
        """Return A e11^2 + B e22^2 + 2 C e12^2 (the square of eq. 13)."""
        return (self.a * err[0, 0] ** 2 + self.b * err[1, 1] ** 2
                + 2.0 * self.c * err[0, 1] ** 2)

    def update(self, x: FloatArray) -> None:
        key = x.tobytes()
        if key == self.key:
            return
        self.key = key
        n = self.n
        values = x.tolist()
        cos, sin = math.cos, math.sin
        # Eq. 7-8 with absolute link angles phi_i = q_1 + ... + q_i; column j of J sums the
        # rotated link vectors from j to the tip.
        phi = 0.0
        lc, ls = [0.0] * n, [0.0] * n
        for i, (length, qi) in enumerate(zip(self.lengths, values[:n])):
            phi += qi
            lc[i] = length * cos(phi)
            ls[i] = length * sin(phi)
        j0, j1 = [0.0] * n, [0.0] * n
        acc0 = acc1 = 0.0
        for i in range(n - 1, -1, -1):
            acc0 -= ls[i]
            acc1 += lc[i]
            j0[i], j1[i] = acc0, acc1
        self.j0, self.j1 = j0, j1
        self.ex, self.ey = acc1, -acc0
        w = [1.0 / v for v in values[n:]]
        self.w = w
        c00 = c01 = c11 = 0.0
        for wi, a0, a1 in zip(w, j0, j1):
            c00 += wi * a0 * a0
            c01 += wi * a0 * a1
            c11 += wi * a1 * a1
        # Cauchy-Binet: det C = sum_{i<j} w_i w_j (J_i x J_j)^2, free of the cancellation of
        # c00 c11 - c01^2 near singular configurations.
        det = 0.0
        for i, j in self.pairs:
            cross = j0[i] * j1[j] - j0[j] * j1[i]
            det += w[i] * w[j] * cross * cross
        # Near a singularity K_c grows without bound; flooring det keeps f finite (a huge value
        # SLSQP's line search backs off from) instead of inf/NaN, which would end the solve.
        det = max(det, 1e-16 * (c00 + c11) ** 2, 1e-300)
        # Eq. 10 for a 2x2: K_c = adj(C) / det(C).
        self.k00, self.k01, self.k11 = c11 / det, -c01 / det, c00 / det
        self.e00 = self.t00 - self.k00
        self.e01 = self.t01 - self.k01
        self.e11 = self.t11 - self.k11
        # The square of eq. 13 is minimised: eq. 13 itself is a cone at its zero (not
        # differentiable there), which breaks SLSQP's quasi-Newton model exactly where a
        # reachable target's solution lies; the square is smooth with the same minimisers.
        self.sq = (self.a * self.e00 * self.e00 + self.b * self.e11 * self.e11
                   + 2.0 * self.c * self.e01 * self.e01)

    def fun(self, x: FloatArray) -> float:
        self.update(x)
        return self.sq * self.f_scale

    def grad(self, x: FloatArray) -> FloatArray:
        self.update(x)
        n = self.n
        # d(f^2)/dtheta = sum_ab W_ab dK_ab with W = d(f^2)/dK and dK = -K dC K, so
        # d(f^2)/dtheta = -<S, dC/dtheta> with S = K W K.
        w00, w01, w11 = -2.0 * self.a * self.e00, -2.0 * self.c * self.e01, \
            -2.0 * self.b * self.e11
        k00, k01, k11 = self.k00, self.k01, self.k11
        m00, m01 = w00 * k00 + w01 * k01, w00 * k01 + w01 * k11
        m10, m11 = w01 * k00 + w11 * k01, w01 * k01 + w11 * k11
        s00 = k00 * m00 + k01 * m10
        s01 = k00 * m01 + k01 * m11
        s11 = k01 * m01 + k11 * m11
        j0, j1, w = self.j0, self.j1, self.w
        grad = [0.0] * (2 * n)
        # q part: dC/dq_m = M_m + M_m^T with M_m = R J_m A_m^T + sum_{j>=m} w_j R J_j J_j^T,
        # R the +90 deg rotation (dJ_j/dq_m = R J_max(j,m)) and A_m = sum_{j<m} w_j J_j; so
        # -<S, dC/dq_m> = -2 (R J_m . S A_m + sum_{j>=m} w_j R J_j . S J_j).
        tail = 0.0
        tails = [0.0] * n
        for j in range(n - 1, -1, -1):
            sj0 = s00 * j0[j] + s01 * j1[j]
            sj1 = s01 * j0[j] + s11 * j1[j]
            wj = w[j]
            # k part: dC/dk_j = -w_j^2 J_j J_j^T.
            grad[n + j] = wj * wj * (j0[j] * sj0 + j1[j] * sj1)
            tail += wj * (j0[j] * sj1 - j1[j] * sj0)
            tails[j] = tail
        a0 = a1 = 0.0
        for m in range(n):
            sa0 = s00 * a0 + s01 * a1
            sa1 = s01 * a0 + s11 * a1
            grad[m] = -2.0 * (j0[m] * sa1 - j1[m] * sa0 + tails[m])
            a0 += w[m] * j0[m]
            a1 += w[m] * j1[m]
        out = np.array(grad)
        out *= self.f_scale
        return out

    def con(self, x: FloatArray) -> FloatArray:
        self.update(x)
        return np.array([(self.ex - self.px) * self.p_scale, (self.ey - self.py) * self.p_scale])

    def con_jac(self, x: FloatArray) -> FloatArray:
        self.update(x)
        out = self.con_jac_out.copy()
        out[0, :self.n] = self.j0
        out[1, :self.n] = self.j1
        out[:, :self.n] *= self.p_scale
        return out

    @property
    def p(self) -> FloatArray:
        """EE position at the last x [m]."""
        return np.array([self.ex, self.ey])

    @property
    def stiffness(self) -> FloatArray:
        """K_c at the last x [N/m] (with the singularity floor)."""
        return np.array([[self.k00, self.k01], [self.k01, self.k11]])


@dataclass
class _Local:
    x: FloatArray
    position_error: float
    norm: float
    n_iterations: int
    #: Stopped early by the time budget or ``should_stop``.
    cut_short: bool = False


def _local_solve(problem: _Problem, x0: FloatArray, bounds: list[tuple[float, float]],
                 opts: dict[str, object], out_of_time: Callable[[], bool]) -> _Local:
    lower = np.array([b[0] for b in bounds])
    upper = np.array([b[1] for b in bounds])
    # Stop as soon as the iterate is well inside the success tolerances: at a reachable target
    # f -> 0, where SLSQP's relative progress tests can keep it iterating on rounding noise
    # until maxiter (a warm start at an exact solution would otherwise cost maxiter steps).
    position_goal = float(opts['position_tol']) * _STOP_MARGIN
    norm_goal_sq = (float(opts['objective_tol']) * _STOP_MARGIN) ** 2

    def reached() -> bool:
        return (math.hypot(problem.ex - problem.px, problem.ey - problem.py) <= position_goal
                and problem.sq <= norm_goal_sq)

    cut_short = [False]

    def stop_when_reached(intermediate_result) -> None:
        problem.update(intermediate_result.x)
        if reached():
            raise StopIteration
        if out_of_time():
            # SLSQP returns its current iterate, which the caller ranks as any other.
            cut_short[0] = True
            raise StopIteration

    problem.update(x0)
    n_iterations = 0
    x = x0
    if not reached():
        res = minimize(problem.fun, x0, jac=problem.grad, method='SLSQP', bounds=bounds,
                       constraints=({'type': 'eq', 'fun': problem.con,
                                     'jac': problem.con_jac},),
                       callback=stop_when_reached,
                       options={'maxiter': int(opts['maxiter']), 'ftol': float(opts['ftol'])})
        x = np.clip(res.x, lower, upper)
        n_iterations = int(res.nit)
    problem.update(x)
    return _Local(x=x, position_error=math.hypot(problem.ex - problem.px, problem.ey - problem.py),
                  norm=math.sqrt(max(problem.sq, 0.0)), n_iterations=n_iterations,
                  cut_short=cut_short[0])


def _singular_nudge(arm: PlanarArm, q: FloatArray, k: FloatArray) -> FloatArray:
    """Move a start off a kinematic singularity, where eq. 10 and its gradient are infinite."""
    if arm.compliance_ratio(q, k) > 1e-8:
        return q
    # Bend alternate joints by 0.1 rad towards the inside of their limits.
    nudged = q + 0.1 * np.where(np.arange(arm.n_joints) % 2 == 0, 1.0, -1.0)
    return np.clip(nudged, arm.joint_limits[:, 0], arm.joint_limits[:, 1])


def _better(a: _Local, b: _Local | None, position_tol: float) -> bool:
    """Order solutions: position reached first, then the smaller norm (else position error)."""
    if b is None:
        return True
    a_ok, b_ok = a.position_error <= position_tol, b.position_error <= position_tol
    if a_ok != b_ok:
        return a_ok
    if a_ok:
        return a.norm < b.norm
    return a.position_error < b.position_error


def _result(arm: PlanarArm, problem: _Problem, x: FloatArray, status: str, message: str,
            n_starts: int, n_iterations: int, solve_time: float, weights: FloatArray
            ) -> ShapingResult:
    n = arm.n_joints
    q, k = x[:n].copy(), x[n:].copy()
    problem.update(x)
    try:
        stiffness = arm.cartesian_stiffness(q, k)
        err = problem.target - stiffness
        sq = problem.weighted_sq(err)
    except ValueError:
        stiffness = np.full((2, 2), np.nan)
        sq = math.inf
    position = problem.p.copy()
    return ShapingResult(
        q=q, k=k, position=position, stiffness=stiffness, norm=math.sqrt(sq),
        success=status == STATUS_OK, message=message, status=status, n_starts=n_starts,
        solve_time=solve_time,
        position_error=float(np.hypot(*(position - problem.position))),
        n_iterations=n_iterations, objective=math.sqrt(sq),
        target_position=problem.position.copy(), target_stiffness=problem.target.copy(),
        weights=weights.copy())


def _solve(arm: PlanarArm, problem: _Problem, q0: FloatArray, k0: FloatArray,
           weights: FloatArray, opts: dict[str, object], rng: np.random.Generator,
           reference: FloatArray | None = None) -> ShapingResult:
    """Run the (multi-)start search; with a reference, prefer the successful nearest to it."""
    clock: Callable[[], float] = opts['clock']
    start_time = clock()
    deadline = start_time + float(opts['time_budget'])
    timed = math.isfinite(deadline)  # without a budget the clock is read only for solve_time
    should_stop: Callable[[], bool] | None = opts['should_stop']

    def out_of_time() -> bool:
        return ((timed and clock() >= deadline)
                or (should_stop is not None and bool(should_stop())))

    n = arm.n_joints
    position_tol = float(opts['position_tol'])
    objective_tol = float(opts['objective_tol'])
    radius = float(np.hypot(*problem.position))
    if not arm.in_workspace(problem.position, tol=position_tol):
        x = np.concatenate((q0, k0))
        message = (f'position outside the workspace: |p| = {radius:.6g} m is not within '
                   f'[{arm.min_reach:.6g}, {arm.max_reach:.6g}] m; not solved')
        return _result(arm, problem, x, STATUS_OUTSIDE_WORKSPACE, message, 0, 0,
                       clock() - start_time, weights)
    bounds = [tuple(b) for b in np.vstack((arm.joint_limits, arm.stiffness_limits))]
    q_lo, q_hi = arm.joint_limits[:, 0], arm.joint_limits[:, 1]
    k_lo, k_hi = arm.stiffness_limits[:, 0], arm.stiffness_limits[:, 1]
    best: _Local | None = None
    best_success: _Local | None = None
    n_iterations = 0
    n_run = 0
    stopped = False
    for start in range(int(opts['n_starts'])):
        if start > 0 and out_of_time():
            stopped = True
            break
        if start == 0:
            q_start, k_start = q0, k0
        elif reference is not None and start % 2 == 1:
            # Trajectory mode: every other start stays near the previous point's solution
            # (0.1 rad spread), where the continuous branch is, before trying global seeds.
            q_start = np.clip(reference[:n] + rng.normal(0.0, 0.1, n), q_lo, q_hi)
            k_start = reference[n:]
        else:
            # Deterministic global seeds: uniform joint positions within the limits and
            # log-uniform joint stiffnesses (the stiffness range spans a factor of 26).
            q_start = rng.uniform(q_lo, q_hi)
            k_start = np.exp(rng.uniform(np.log(k_lo), np.log(k_hi)))
        x0 = np.concatenate((_singular_nudge(arm, q_start, k_start), k_start))
        local = _local_solve(problem, x0, bounds, opts, out_of_time)
        n_run += 1
        stopped = local.cut_short
        n_iterations += local.n_iterations
        if _better(local, best, position_tol):
            best = local
        if local.position_error <= position_tol and local.norm <= objective_tol:
            if reference is None:
                best_success = local
                break
            step = float(np.max(np.abs(local.x[:n] - reference[:n])))
            if best_success is None or step < float(
                    np.max(np.abs(best_success.x[:n] - reference[:n]))):
                best_success = local
            if step <= float(opts['max_joint_step']):
                break
        if stopped:
            break
    elapsed = clock() - start_time
    if best_success is not None:
        message = (f'target reached: position error {best_success.position_error:.3g} m, '
                   f'norm {best_success.norm:.3g} N/m')
        return _result(arm, problem, best_success.x, STATUS_OK, message, n_run, n_iterations,
                       elapsed, weights)
    assert best is not None
    if stopped:
        budget = float(opts['time_budget'])
        why = (f'the time budget of {budget:g} s ran out' if timed and clock() >= deadline
               else 'the solve was stopped')
        message = (f'{why} after {n_run} start(s) without reaching the target; best found: '
                   f'position error {best.position_error:.3g} m, norm {best.norm:.6g} N/m')
        return _result(arm, problem, best.x, STATUS_TIME_BUDGET, message, n_run, n_iterations,
                       elapsed, weights)
    if best.position_error > position_tol:
        # Tell "the position is out of reach" from "the position is reachable, but not with
        # anything near this stiffness": solve the position alone (eq. 14-15). On the
        # workspace boundary, for one, only the singular stretched arm reaches the point, and
        # there K_c is infinite, so the stiffness objective keeps SLSQP off it.
        q_ik = _inverse_kinematics(arm, problem.position, best.x[:n], position_tol)
        if q_ik is None and not np.array_equal(q0, best.x[:n]):
            q_ik = _inverse_kinematics(arm, problem.position, q0, position_tol)
        if q_ik is not None:
            x = np.concatenate((q_ik, best.x[n:]))
            message = (f'stiffness not achievable at this position: the position is reachable '
                       f'(by inverse kinematics), but the shaping solver could not reach it '
                       f'with the stiffness target after {n_run} start(s) (best position error '
                       f'{best.position_error:.3g} m); near the workspace boundary the arm is '
                       f'singular and K_c unbounded')
            return _result(arm, problem, x, STATUS_STIFFNESS_UNREACHABLE, message, n_run,
                           n_iterations, clock() - start_time, weights)
        status = STATUS_POSITION_UNREACHABLE
        message = (f'position not reachable: best position error {best.position_error:.3g} m '
                   f'> position_tol {position_tol:.3g} m after {n_run} start(s); the target is '
                   f'inside the workspace annulus, so the joint limits keep it out of reach '
                   f'(or more starts are needed)')
    else:
        status = STATUS_STIFFNESS_UNREACHABLE
        message = (f'stiffness not achievable at this position: position reached, but the '
                   f'best norm {best.norm:.6g} N/m > objective_tol {objective_tol:.3g} N/m '
                   f'after {n_run} start(s); the joint stiffness limits keep it out of reach '
                   f'(or more starts are needed: a global optimum is not guaranteed)')
    return _result(arm, problem, best.x, status, message, n_run, n_iterations, elapsed, weights)


def _inverse_kinematics(arm: PlanarArm, position: FloatArray, q_start: FloatArray,
                        tol: float, max_iter: int = 200) -> FloatArray | None:
    """
    Return joint positions within the limits that reach `position` (eq. 7-8), or None.

    Damped least squares (Levenberg-Marquardt on the position error), projected on the joint
    limits; the damping grows when a step does not reduce the error, so it also converges onto
    singular configurations such as the stretched arm.

    """
    lengths = np.asarray(arm.link_lengths)
    lower, upper = arm.joint_limits[:, 0], arm.joint_limits[:, 1]
    q = np.clip(np.asarray(q_start, dtype=float), lower, upper)
    p, jac = forward_kinematics(lengths, q)
    err = position - p
    err_norm = float(np.hypot(*err))
    damping = 1e-3 * arm.max_reach ** 2
    for _ in range(max_iter):
        if err_norm <= tol:
            return q
        step = jac.T @ np.linalg.solve(jac @ jac.T + damping * np.eye(2), err)
        q_new = np.clip(q + step, lower, upper)
        p_new, jac_new = forward_kinematics(lengths, q_new)
        err_new = position - p_new
        new_norm = float(np.hypot(*err_new))
        if new_norm < err_norm:
            q, jac, err, err_norm = q_new, jac_new, err_new, new_norm
            damping = max(damping * 0.3, 1e-12 * arm.max_reach ** 2)
        else:
            damping *= 10.0
            if damping > 1e6 * arm.max_reach ** 2:
                break
    return q if err_norm <= tol else None


def _check_arm(arm: object) -> PlanarArm:
    if not isinstance(arm, PlanarArm):
        raise TypeError(f'arm must be a PlanarArm; got {type(arm).__name__}')
    if arm.n_joints < 2:
        raise ValueError('arm must have at least 2 joints: a one-link arm has no finite '
                         'Cartesian stiffness (eq. 10)')
    return arm


# -- public API ------------------------------------------------------------------------------

def shape_stiffness(arm: PlanarArm, target_position: npt.ArrayLike,
                    target_stiffness: npt.ArrayLike,
                    weights: Sequence[float] | npt.ArrayLike = (1.0, 1.0),
                    q0: npt.ArrayLike | None = None, k0: npt.ArrayLike | None = None,
                    **options: object) -> ShapingResult:
    """
    Find joint positions and stiffnesses that realise an EE position and Cartesian stiffness.

    Minimises the square of eq. 13 subject to FK(q) = target_position (eq. 14-15) and the joint
    position and stiffness bounds of `arm`, by scipy's SLSQP with analytic gradients.

    Parameters
    ----------
    arm : PlanarArm
        The robot (at least 2 joints).
    target_position : array_like, shape (2,)
        Desired EE (x, y) [m].
    target_stiffness : array_like, shape (2,) or (2, 2)
        (k_cd_x, k_cd_y) [N/m], both positive, for the article's diagonal objective (eq. 13;
        the coupling k_c12 is left free), or a symmetric positive definite 2x2 K_c [N/m] to
        shape the coupling too. The entry of an axis whose weight is 0 is ignored (any finite
        value, e.g. 0; a full target is then checked only for its shaped diagonal).
    weights : array_like, shape (2,) or (3,)
        (A, B) of eq. 13, non-negative; A = 0 or B = 0 shapes one axis only. A full target adds
        the term 2 C (k_cd12 - k_c12)^2 (so A = B = C = 1 is the Frobenius norm of the error);
        C defaults to 1 and may be given as a third weight.
    q0 : array_like, shape (n_joints,), optional
        Start joint positions [rad], e.g. the current configuration (warm start); clipped to
        the limits. Default 0.5 rad per joint.
    k0 : array_like, shape (n_joints,), optional
        Start joint stiffnesses [N*m/rad]; default 5 (the article's initial stiffness).
    **options
        n_starts : int, default 20
            1 is a single local solve from (q0, k0); more add deterministic random starts
            (joint positions uniform in the limits, stiffnesses log-uniform), stopping at the
            first start that succeeds. On random reachable targets of the article's arm one
            start solves ~79 %, 10 starts ~99.5 %, 20 ~99.8 % (800 targets); the early stop
            keeps the typical cost at 1-2 starts, and an unreachable target costs all of them.
        seed : int, default 0
            Seed of the random starts.
        position_tol : float, default 1e-6
            Accepted position error [m].
        objective_tol : float, default 1e-6
            Accepted eq. 13 norm [N/m].
        maxiter : int, default 100
            SLSQP iterations per start.
        ftol : float, default 1e-16
            SLSQP's accuracy on the scaled objective (the squared norm over the squared
            weighted target) and on the constraint (scaled by the reach).
        max_joint_step : float, default 0.5
            Used by `shape_trajectory` only [rad].
        clock : callable, default time.perf_counter
            Source of seconds for `solve_time` and `time_budget` (inject a fake for
            deterministic tests).
        time_budget : float, default inf
            Seconds after which no further start begins and the running SLSQP stops at its
            next iteration; without success by then the result has status 'time_budget' and
            is the best solution found.
        should_stop : callable, optional
            Polled as often as the budget; returning True stops the solve the same way (a
            node passes "is shutting down", so a solve never holds up shutdown).

    Returns
    -------
    ShapingResult
        Success or the best solution found with a message saying what is unreachable. Targets
        outside the workspace annulus are answered without solving (n_starts = 0).

    Raises
    ------
    ValueError
        Malformed input (NaN, wrong shapes, a non-positive stiffness target on a weighted
        axis, negative weights, bad options), naming the argument.
    TypeError
        `arm` not a PlanarArm, or an unknown option.

    """
    arm = _check_arm(arm)
    position = _target_position(target_position)
    target, weight_vec = _target_and_weights(target_stiffness, weights)
    opts = _options(options)
    q_start, k_start = _initial(arm, q0, k0)
    problem = _Problem(arm, position, target, weight_vec)
    rng = np.random.default_rng(int(opts['seed']))
    return _solve(arm, problem, q_start, k_start, weight_vec, opts, rng)


def shape_trajectory(arm: PlanarArm, positions: npt.ArrayLike, stiffnesses: npt.ArrayLike,
                     weights: Sequence[float] | npt.ArrayLike = (1.0, 1.0),
                     q0: npt.ArrayLike | None = None, k0: npt.ArrayLike | None = None,
                     **options: object) -> TrajectoryResult:
    """
    Shape the stiffness along a sequence of targets, keeping the joints continuous.

    Each point is solved by `shape_stiffness`'s search warm-started from the previous point's
    solution (the first from q0, k0). SLSQP from a nearby start converges to a nearby solution,
    so the joints follow the path. Guard against branch flips (the solution manifold has other
    components, e.g. elbow up/down): when the warm solve fails, or succeeds with a joint jump
    larger than `max_joint_step`, further starts are tried (alternately near the previous
    solution, 0.1 rad spread, and global seeds), stopping at the first within `max_joint_step`;
    the successful solution closest to the previous one (max joint change) is kept.

    Parameters
    ----------
    arm : PlanarArm
        The robot (at least 2 joints).
    positions : array_like, shape (n_points, 2)
        Desired EE positions [m].
    stiffnesses : array_like, shape (n_points, 2) or (n_points, 2, 2)
        Desired (kx, ky) or full K_c per point [N/m], as in `shape_stiffness`.
    weights : array_like, shape (2,) or (3,)
        As in `shape_stiffness`, for every point.
    q0, k0 : array_like, shape (n_joints,), optional
        Configuration before the first point (the current one) [rad], [N*m/rad].
    **options
        As in `shape_stiffness`; `max_joint_step` [rad] (default 0.5) sets when a jump counts
        as a branch flip. A point that fails does not become the next warm start unless it
        reached the position.

    Returns
    -------
    TrajectoryResult
        Per-point results and stacked q, k.

    """
    arm = _check_arm(arm)
    points = finite_array(positions, 'positions')
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 1:
        raise ValueError(f'positions must have shape (n_points, 2); got shape {points.shape}')
    m = points.shape[0]
    targets = finite_array(stiffnesses, 'stiffnesses')
    if targets.shape not in ((m, 2), (m, 2, 2)):
        raise ValueError(f'stiffnesses must have shape ({m}, 2) or ({m}, 2, 2); '
                         f'got shape {targets.shape}')
    # Validate every target before solving any, so bad input costs nothing.
    _weights(weights, targets.ndim == 3)
    problems = []
    for i in range(m):
        try:
            target, weight_vec = _target_and_weights(targets[i], weights)
        except ValueError as exc:
            raise ValueError(f'stiffnesses[{i}]: {exc}') from None
        problems.append((_Problem(arm, points[i], target, weight_vec), weight_vec))
    opts = _options(options)
    clock: Callable[[], float] = opts['clock']
    start_time = clock()
    q_prev, k_prev = _initial(arm, q0, k0)
    q_first = q_prev.copy()
    rng = np.random.default_rng(int(opts['seed']))
    results: list[ShapingResult] = []
    for problem, weight_vec in problems:
        reference = np.concatenate((q_prev, k_prev))
        result = _solve(arm, problem, q_prev, k_prev, weight_vec, opts, rng,
                        reference=reference)
        results.append(result)
        if result.success or result.status == STATUS_STIFFNESS_UNREACHABLE:
            q_prev, k_prev = result.q, result.k
    q_all = np.array([r.q for r in results])
    k_all = np.array([r.k for r in results])
    steps = np.abs(np.diff(np.vstack((q_first, q_all)), axis=0))
    n_failed = sum(not r.success for r in results)
    return TrajectoryResult(points=results, q=q_all, k=k_all, success=n_failed == 0,
                            n_failed=n_failed, max_joint_step=float(np.max(steps)),
                            solve_time=clock() - start_time)
