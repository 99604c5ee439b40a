"""
Cartesian stiffness from end-effector forces and displacements (method.md eq. 16-21).

Near its equilibrium the arm behaves as a linear spring, F = K_c dX (eq. 17). Perturbing the end
effector with N random XY motions and stacking eq. 17 gives the 2N x 3 linear system of eq. 18 in
(k_c11, k_c12, k_c22), solved here by (weighted, optionally robust) least squares. On top of the
article's estimator this module handles what real sensors need:

- an unknown equilibrium position and an F/T bias (a constant force offset fitted with K_c);
- outliers (iteratively reweighted least squares with a Huber, soft-L1 or Cauchy loss);
- the estimate's uncertainty (covariance, standard errors, condition number);
- refusal of data that do not excite both directions;
- online use through a sliding window and/or exponential forgetting.

Sign convention used everywhere in this module: ``forces`` are the forces applied *to* the end
effector by the perturbing robot (the external force the arm resists), in the same XY frame as
``positions``. Holding the end effector at +dx from its equilibrium takes F_x = +k dx, so a spring
gives a positive stiffness, as in eq. 17. An F/T sensor on the perturber's flange usually reports
the opposite, the force the end effector exerts on the tool (the arm's reaction): negate such
readings, and rotate them into the position frame, before calling.

The ellipse of a stiffness matrix (article Fig. 9) comes from its eigen-decomposition; the
orientation error between a commanded and an estimated matrix is the angle between the major axes,
which the article reports as a percentage of 180 degrees.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    'ROBUST_LOSSES',
    'OnlineStiffnessEstimator',
    'StiffnessEstimate',
    'ellipse',
    'estimate_stiffness',
    'is_positive_definite',
    'orientation_error',
    'orientation_error_percent',
    'relative_error',
]

FloatArray = npt.NDArray[np.float64]

# Losses accepted by estimate_stiffness(loss=...); 'linear' is plain least squares (eq. 18).
ROBUST_LOSSES = ('linear', 'huber', 'soft_l1', 'cauchy')

# Median of a Rayleigh distribution with unit scale, sqrt(2 ln 2): the norm of a 2-D residual with
# independent N(0, sigma^2) components has median 1.1774 sigma, which turns the median residual
# norm into a robust estimate of the per-component force noise.
_RAYLEIGH_MEDIAN = math.sqrt(2.0 * math.log(2.0))

# Relative eigenvalue gap below which a matrix counts as isotropic (its ellipse is a circle and has
# no orientation).
_ISOTROPIC_GAP = 1e-9

_DEFAULT_OPTIONS: dict[str, Any] = {
    'fit_bias': True,
    'loss': 'linear',
    'tuning': 2.5,
    'f_scale': None,
    'weights': None,
    'max_iter': 100,
    'tol': 1e-10,
    'min_excitation': 0.05,
    'min_displacement': 1e-4,
}


@dataclass(frozen=True)
class StiffnessEstimate:
    """
    Result of a Cartesian stiffness estimate (method.md eq. 18).

    The fitted model is ``F = matrix @ (X - reference_position) + offset`` for end-effector
    positions X [m] and forces F [N] applied to the end effector (see the module docstring for the
    sign). ``predict_forces`` evaluates it (eq. 21).

    Attributes
    ----------
    matrix : ndarray, shape (2, 2)
        Symmetric Cartesian stiffness K_c [N/m].
    bias : ndarray, shape (2,) or None
        F/T force bias [N]. The fitted bias when an equilibrium was given and ``fit_bias`` is
        true; zeros when ``fit_bias`` is false (bias assumed absent); None when neither the
        equilibrium nor the bias was given, because contact data alone cannot tell them apart.
    equilibrium : ndarray, shape (2,) or None
        Equilibrium position X_eq [m]: the given one, or, when ``fit_bias`` is false, the
        position where the fitted force vanishes; None when it is not identifiable.
    zero_force_position : ndarray, shape (2,) or None
        Position [m] where the fitted force vanishes (equals the equilibrium if the F/T bias is
        zero); None if ``matrix`` is singular.
    reference_position : ndarray, shape (2,)
        Position [m] the displacements are taken from: the given equilibrium, or the weighted
        mean of the positions.
    offset : ndarray, shape (2,)
        Fitted force [N] at ``reference_position``.
    residual_rms : float
        RMS of all 2N force residual components [N], unweighted (outliers included).
    force_noise_std : float
        Estimated standard deviation of one force component's noise [N] (robust estimate for
        robust losses).
    n_samples : int
        Number of samples N used.
    covariance : ndarray, shape (3, 3)
        Covariance of (k11, k12, k22) [(N/m)^2].
    std_errors : ndarray, shape (3,)
        Standard errors of (k11, k12, k22) [N/m].
    parameter_covariance : ndarray, shape (n_params, n_params)
        Covariance of all fitted parameters: (k11, k12, k22) followed by the two offset
        components when an offset was fitted.
    condition_number : float
        Ratio of the largest to the smallest singular value of the (weighted, centred when an
        offset is fitted) displacement matrix: 1 for perturbations equally spread in X and Y,
        large when they are nearly along one line.
    r_squared : float
        Coefficient of determination of the force fit (both components together).
    positive_definite : bool
        Whether ``matrix`` is positive definite (a physically meaningful spring).
    sample_weights : ndarray, shape (N,)
        Final weight of each sample (user weights times robust weights, normalised to mean 1
        over the user weights); small values flag outliers.
    loss : str
        Loss used.
    success : bool
        False when the robust iteration did not converge within ``max_iter``.
    message : str
        What happened.
    n_iterations : int
        Robust iterations done (0 for the linear loss).

    """

    matrix: FloatArray
    bias: FloatArray | None
    equilibrium: FloatArray | None
    zero_force_position: FloatArray | None
    reference_position: FloatArray
    offset: FloatArray
    residual_rms: float
    force_noise_std: float
    n_samples: int
    covariance: FloatArray
    std_errors: FloatArray
    parameter_covariance: FloatArray
    condition_number: float
    r_squared: float
    positive_definite: bool
    sample_weights: FloatArray = field(repr=False)
    loss: str = 'linear'
    success: bool = True
    message: str = ''
    n_iterations: int = 0

    @property
    def stiffness_vector(self) -> FloatArray:
        """Return (k11, k12, k22) [N/m], the unknowns of eq. 18."""
        k = self.matrix
        return np.array([k[0, 0], k[0, 1], k[1, 1]])

    def predict_forces(self, positions: npt.ArrayLike) -> FloatArray:
        """
        Re-estimate the forces from the fitted matrix (method.md eq. 21).

        Parameters
        ----------
        positions : array_like, shape (M, 2) or (2,)
            Absolute end-effector positions [m].

        Returns
        -------
        ndarray, shape (M, 2) or (2,)
            Forces applied to the end effector [N], F = K_c (X - reference_position) + offset.

        """
        x = np.asarray(positions, dtype=float)
        if x.shape[-1:] != (2,) or x.ndim not in (1, 2):
            raise ValueError(f'positions must have shape (M, 2) or (2,), got {x.shape}')
        if not np.all(np.isfinite(x)):
            raise ValueError('positions must be finite')
        return (x - self.reference_position) @ self.matrix.T + self.offset


def _validated_samples(positions: npt.ArrayLike,
                       forces: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    x = np.asarray(positions, dtype=float)
    f = np.asarray(forces, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f'positions must have shape (N, 2) [m], got {x.shape}')
    if f.ndim != 2 or f.shape[1] != 2:
        raise ValueError(f'forces must have shape (N, 2) [N], got {f.shape}')
    if f.shape[0] != x.shape[0]:
        raise ValueError(
            f'positions and forces must have the same number of samples, got {x.shape[0]} '
            f'and {f.shape[0]}')
    if not np.all(np.isfinite(x)):
        raise ValueError('positions contain NaN or inf')
    if not np.all(np.isfinite(f)):
        raise ValueError('forces contain NaN or inf')
    return x, f


def _validated_options(options: dict[str, Any]) -> dict[str, Any]:
    unknown = set(options) - set(_DEFAULT_OPTIONS)
    if unknown:
        raise TypeError(f'unknown option(s) {sorted(unknown)}; known: {sorted(_DEFAULT_OPTIONS)}')
    opts = dict(_DEFAULT_OPTIONS)
    opts.update(options)
    if opts['loss'] not in ROBUST_LOSSES:
        raise ValueError(f'loss must be one of {ROBUST_LOSSES}, got {opts["loss"]!r}')
    for name in ('tuning', 'tol', 'min_excitation', 'min_displacement'):
        value = opts[name]
        if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f'{name} must be a finite number >= 0, got {value!r}')
    if opts['tuning'] <= 0:
        raise ValueError(f'tuning must be > 0, got {opts["tuning"]!r}')
    if opts['f_scale'] is not None:
        fs = opts['f_scale']
        if not isinstance(fs, (int, float)) or not math.isfinite(fs) or fs <= 0:
            raise ValueError(f'f_scale must be None or a finite force > 0 [N], got {fs!r}')
    if not isinstance(opts['max_iter'], int) or opts['max_iter'] < 1:
        raise ValueError(f'max_iter must be an int >= 1, got {opts["max_iter"]!r}')
    opts['fit_bias'] = bool(opts['fit_bias'])
    return opts


def _robust_weights(loss: str, u: FloatArray) -> FloatArray:
    # IRLS weights rho'(z) for z = u^2, with rho as in scipy.optimize.least_squares:
    # huber rho = z (z <= 1) or 2 sqrt(z) - 1; soft_l1 rho = 2 (sqrt(1 + z) - 1);
    # cauchy rho = ln(1 + z).
    if loss == 'huber':
        return np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1.0))
    if loss == 'soft_l1':
        return 1.0 / np.sqrt(1.0 + u * u)
    if loss == 'cauchy':
        return 1.0 / (1.0 + u * u)
    return np.ones_like(u)


def _design(dx: FloatArray, fit_offset: bool) -> FloatArray:
    # Eq. 18: per sample, F_x = k11 dx + k12 dy (+ c_x) and F_y = k12 dx + k22 dy (+ c_y);
    # rows are interleaved (F_x,1, F_y,1, F_x,2, ...).
    n = dx.shape[0]
    n_params = 5 if fit_offset else 3
    a = np.zeros((2 * n, n_params))
    a[0::2, 0] = dx[:, 0]
    a[0::2, 1] = dx[:, 1]
    a[1::2, 1] = dx[:, 0]
    a[1::2, 2] = dx[:, 1]
    if fit_offset:
        a[0::2, 3] = 1.0
        a[1::2, 4] = 1.0
    return a


def _weighted_solve(a: FloatArray, b: FloatArray,
                    w_rows: FloatArray) -> tuple[FloatArray, FloatArray]:
    """
    Solve min sum w (a theta - b)^2 and return (theta, (A^T W A)^-1).

    Columns are scaled to unit norm first: displacements are centimetres while the offset
    columns are ones, and the scaling keeps the SVD and the inverse well conditioned.
    """
    sw = np.sqrt(w_rows)
    aw = a * sw[:, None]
    scale = np.linalg.norm(aw, axis=0)
    scale[scale == 0.0] = 1.0
    aws = aw / scale
    theta_s, *_ = np.linalg.lstsq(aws, b * sw, rcond=None)
    inv_normal = np.linalg.pinv(aws.T @ aws) / np.outer(scale, scale)
    return theta_s / scale, inv_normal


def _excitation(dx: FloatArray, w: FloatArray, centre: bool) -> tuple[float, float, float]:
    # Singular values of the weighted (centred) displacement matrix: how well the perturbations
    # excite both directions. Returns (largest, smallest, angle of the weakest direction [rad]).
    if centre:
        dx = dx - (w @ dx) / w.sum()
    d = dx * np.sqrt(w / w.mean())[:, None]
    _, s, vt = np.linalg.svd(d, full_matrices=False)
    weak = vt[-1]
    return float(s[0]), float(s[-1]), math.atan2(weak[1], weak[0])


def estimate_stiffness(positions: npt.ArrayLike, forces: npt.ArrayLike,
                       equilibrium: npt.ArrayLike | None = None,
                       **options: Any) -> StiffnessEstimate:
    """
    Estimate the symmetric Cartesian stiffness K_c by least squares (method.md eq. 18).

    Fits F = K_c (X - X_eq) + bias (eq. 17 plus an F/T bias). With ``equilibrium=None`` a
    constant force offset is fitted with K_c; it absorbs both the unknown equilibrium and the
    F/T bias, which contact data alone cannot tell apart. With a given equilibrium only the bias
    is fitted (or nothing, with ``fit_bias=False``: the article's plain eq. 18).

    Parameters
    ----------
    positions : array_like, shape (N, 2)
        Absolute end-effector positions [m], N >= 3.
    forces : array_like, shape (N, 2)
        Forces applied *to* the end effector by the perturber [N], same frame as positions.
        Holding the end effector at +dx needs F = +K dx, so springs give positive K (eq. 17).
        Negate an F/T sensor's reading of the end effector's reaction on the tool.
    equilibrium : array_like, shape (2,), optional
        Known equilibrium position X_eq [m].
    **options
        fit_bias : bool, default True
            Fit a constant F/T bias. With ``equilibrium=None`` and ``fit_bias=False`` the bias
            is assumed zero, so the equilibrium is identified as the zero-force position.
        loss : {'linear', 'huber', 'soft_l1', 'cauchy'}, default 'linear'
            'linear' is plain least squares; the others are solved by iteratively reweighted
            least squares on each sample's residual norm, deterministic.
        tuning : float, default 2.5
            Robust threshold in units of the robust force-noise estimate (median residual norm
            / 1.1774, re-estimated every iteration).
        f_scale : float, optional
            Fixed robust threshold [N], replacing ``tuning`` times the noise estimate.
        weights : array_like, shape (N,), optional
            Non-negative sample weights, read as relative precisions (1 / variance).
        max_iter : int, default 100
            Maximum robust iterations.
        tol : float, default 1e-10
            Robust iteration stops when the relative parameter change is below ``tol``.
        min_excitation : float, default 0.05
            Refuse the data when smallest / largest singular value of the displacement matrix
            is below this (perturbations nearly along one line).
        min_displacement : float, default 1e-4
            Refuse the data when the RMS displacement along the least excited direction is
            below this [m].

    Returns
    -------
    StiffnessEstimate
        The estimate with its uncertainty and quality figures. ``success`` is False only when
        the robust iteration did not converge.

    Raises
    ------
    ValueError
        On malformed input (shapes, NaN or inf, negative weights, fewer than 3 samples) and on
        degenerate data: perturbations that do not excite both X and Y directions.
    TypeError
        On an unknown option.

    Notes
    -----
    The covariance is sigma^2 (A^T W A)^-1 with A the design of eq. 18, W the final weights and
    sigma the force-noise estimate (residual variance for the linear loss, the robust scale
    otherwise). It assumes exact positions: position noise biases stiffness low
    (errors-in-variables), which the covariance does not show.

    """
    x, f = _validated_samples(positions, forces)
    opts = _validated_options(options)
    n = x.shape[0]
    if n < 3:
        raise ValueError(f'positions and forces need at least 3 samples, got {n}')

    if opts['weights'] is None:
        w_user = np.ones(n)
    else:
        w_user = np.asarray(opts['weights'], dtype=float)
        if w_user.shape != (n,):
            raise ValueError(f'weights must have shape ({n},), got {w_user.shape}')
        if not np.all(np.isfinite(w_user)) or np.any(w_user < 0):
            raise ValueError('weights must be finite and >= 0')
        if np.count_nonzero(w_user) < 3:
            raise ValueError('weights must be positive for at least 3 samples')
        w_user = w_user / w_user.mean()

    fit_bias = opts['fit_bias']
    if equilibrium is None:
        fit_offset = True
        reference = (w_user @ x) / w_user.sum()
    else:
        eq = np.asarray(equilibrium, dtype=float)
        if eq.shape != (2,):
            raise ValueError(f'equilibrium must have shape (2,) [m], got {eq.shape}')
        if not np.all(np.isfinite(eq)):
            raise ValueError('equilibrium contains NaN or inf')
        fit_offset = fit_bias
        reference = eq
    dx = x - reference

    # Degenerate data check: with perturbations along one line, eq. 18 cannot separate the
    # stiffness across that line from the coupling, so refuse rather than return noise.
    s_max, s_min, weak_angle = _excitation(dx, w_user, centre=fit_offset)
    if s_max == 0.0:
        raise ValueError('positions do not move: the perturbations excite no direction')
    ratio = s_min / s_max
    weak_rms = s_min / math.sqrt(n)
    if ratio < opts['min_excitation']:
        raise ValueError(
            f'perturbations do not excite both directions: smallest/largest singular value of '
            f'the displacement matrix is {ratio:.3g} < min_excitation={opts["min_excitation"]}; '
            f'move the end effector also along {math.degrees(weak_angle):.1f} deg')
    if weak_rms < opts['min_displacement']:
        raise ValueError(
            f'perturbations do not excite both directions: RMS displacement along '
            f'{math.degrees(weak_angle):.1f} deg is {weak_rms:.3g} m < '
            f'min_displacement={opts["min_displacement"]} m')

    a = _design(dx, fit_offset)
    b = f.reshape(-1)
    n_params = a.shape[1]
    dof = 2 * n - n_params

    loss = opts['loss']
    w = w_user.copy()
    theta, inv_normal = _weighted_solve(a, b, np.repeat(w, 2))
    n_iter = 0
    converged = True
    robust_sigma = None
    if loss != 'linear':
        converged = False
        active = w_user > 0
        for n_iter in range(1, opts['max_iter'] + 1):
            r = (b - a @ theta).reshape(n, 2)
            rnorm = np.sqrt(w_user) * np.linalg.norm(r, axis=1)
            robust_sigma = float(np.median(rnorm[active])) / _RAYLEIGH_MEDIAN
            threshold = opts['f_scale'] or opts['tuning'] * robust_sigma
            if threshold <= 0.0:
                converged = True  # exact fit of the majority: nothing to reweight
                break
            w = w_user * _robust_weights(loss, rnorm / threshold)
            theta_new, inv_normal = _weighted_solve(a, b, np.repeat(w, 2))
            step = np.linalg.norm(theta_new - theta)
            theta = theta_new
            if step <= opts['tol'] * max(np.linalg.norm(theta), 1e-300):
                converged = True
                break
        r = (b - a @ theta).reshape(n, 2)
        rnorm = np.sqrt(w_user) * np.linalg.norm(r, axis=1)
        robust_sigma = float(np.median(rnorm[active])) / _RAYLEIGH_MEDIAN

    k11, k12, k22 = theta[:3]
    matrix = np.array([[k11, k12], [k12, k22]])
    offset = theta[3:5].copy() if fit_offset else np.zeros(2)
    residual = f - (dx @ matrix.T + offset)

    if robust_sigma is None:
        sigma2 = float(np.sum(w[:, None] * residual ** 2)) / dof
    else:
        sigma2 = robust_sigma ** 2
    parameter_covariance = sigma2 * inv_normal
    covariance = parameter_covariance[:3, :3].copy()
    std_errors = np.sqrt(np.maximum(np.diag(covariance), 0.0))

    f_mean = (w_user @ f) / w_user.sum()
    ss_tot = float(np.sum(w_user[:, None] * (f - f_mean) ** 2))
    ss_res = float(np.sum(w_user[:, None] * residual ** 2))
    r_squared = 1.0 - ss_res / ss_tot if ss_tot > 0 else float('nan')

    s_final_max, s_final_min, _ = _excitation(dx, np.maximum(w, 1e-300), centre=fit_offset)
    condition_number = s_final_max / s_final_min if s_final_min > 0 else float('inf')

    eigenvalues = np.linalg.eigvalsh(matrix)
    positive_definite = bool(eigenvalues[0] > 0)
    if abs(eigenvalues[0]) > 1e-12 * max(abs(eigenvalues[1]), 1e-300):
        zero_force = reference - np.linalg.solve(matrix, offset)
    else:
        zero_force = None

    if equilibrium is not None:
        equilibrium_est = reference.copy()
        bias = offset.copy()  # zeros when fit_bias is false
    elif not fit_bias:
        equilibrium_est = None if zero_force is None else zero_force.copy()
        bias = np.zeros(2)
    else:
        equilibrium_est = None
        bias = None

    if converged:
        message = (f'{loss} least squares on {n} samples' if loss == 'linear'
                   else f'{loss} IRLS converged in {n_iter} iterations on {n} samples')
    else:
        message = f'{loss} IRLS did not converge in {opts["max_iter"]} iterations'

    return StiffnessEstimate(
        matrix=matrix,
        bias=bias,
        equilibrium=equilibrium_est,
        zero_force_position=zero_force,
        reference_position=reference.copy(),
        offset=offset,
        residual_rms=float(np.sqrt(np.mean(residual ** 2))),
        force_noise_std=math.sqrt(sigma2),
        n_samples=n,
        covariance=covariance,
        std_errors=std_errors,
        parameter_covariance=parameter_covariance,
        condition_number=float(condition_number),
        r_squared=r_squared,
        positive_definite=positive_definite,
        sample_weights=w,
        loss=loss,
        success=converged,
        message=message,
        n_iterations=n_iter,
    )


class OnlineStiffnessEstimator:
    """
    Stiffness estimate over a stream of samples: sliding window and/or exponential forgetting.

    Samples are kept (at most ``window`` of them, or as many as the forgetting factor leaves
    weight to) and ``estimate()`` re-solves eq. 18 on them with ``estimate_stiffness``; sample i
    of n weighs ``forgetting ** (n - 1 - i)``, so old perturbations fade and the estimate tracks
    a changing stiffness. The estimator never reads a clock: give ``stamp`` to ``add`` and
    ``now`` to ``estimate`` when using ``max_age``.

    Parameters
    ----------
    window : int, optional
        Keep only the newest ``window`` samples (>= 3). None: no count limit.
    forgetting : float, optional
        Exponential forgetting factor per sample, in (0, 1]. None or 1: no forgetting.
    max_age : float, optional
        Drop samples older than ``max_age`` [s] (needs stamps).
    equilibrium : array_like, shape (2,), optional
        Known equilibrium position [m], passed to ``estimate_stiffness``.
    min_weight : float, default 1e-6
        With forgetting, samples whose weight fell below this are discarded.
    max_samples : int, default 100000
        Hard cap on stored samples.
    **options
        Options of ``estimate_stiffness`` (loss, fit_bias, tuning, ...), except ``weights``.

    """

    def __init__(self, window: int | None = 500, forgetting: float | None = None,
                 max_age: float | None = None, equilibrium: npt.ArrayLike | None = None,
                 min_weight: float = 1e-6, max_samples: int = 100_000,
                 **options: Any) -> None:
        if window is not None and (not isinstance(window, int) or window < 3):
            raise ValueError(f'window must be None or an int >= 3, got {window!r}')
        if forgetting is not None:
            if not isinstance(forgetting, (int, float)) or not 0.0 < forgetting <= 1.0:
                raise ValueError(f'forgetting must be None or in (0, 1], got {forgetting!r}')
            if forgetting == 1.0:
                forgetting = None
        if max_age is not None and (not isinstance(max_age, (int, float))
                                    or not math.isfinite(max_age) or max_age <= 0):
            raise ValueError(f'max_age must be None or a time > 0 [s], got {max_age!r}')
        if not 0.0 < min_weight < 1.0:
            raise ValueError(f'min_weight must be in (0, 1), got {min_weight!r}')
        if not isinstance(max_samples, int) or max_samples < 3:
            raise ValueError(f'max_samples must be an int >= 3, got {max_samples!r}')
        if 'weights' in options:
            raise TypeError('weights is not an option of OnlineStiffnessEstimator')
        _validated_options(options)  # fail at construction, not at the first estimate()
        if equilibrium is not None:
            eq = np.asarray(equilibrium, dtype=float)
            if eq.shape != (2,) or not np.all(np.isfinite(eq)):
                raise ValueError(f'equilibrium must be a finite (2,) position [m], got {eq!r}')
            equilibrium = eq
        capacity = max_samples
        if window is not None:
            capacity = min(capacity, window)
        if forgetting is not None:
            horizon = int(math.ceil(math.log(min_weight) / math.log(forgetting))) + 1
            capacity = min(capacity, max(horizon, 3))
        self.window = window
        self.forgetting = forgetting
        self.max_age = max_age
        self.equilibrium = equilibrium
        self.options = dict(options)
        self.capacity = capacity
        self._positions: deque[tuple[float, float]] = deque(maxlen=capacity)
        self._forces: deque[tuple[float, float]] = deque(maxlen=capacity)
        self._stamps: deque[float] = deque(maxlen=capacity)

    @property
    def n_samples(self) -> int:
        """Return the number of stored samples."""
        return len(self._positions)

    @property
    def last_stamp(self) -> float:
        """Return the newest sample's stamp [s] (-inf without samples or stamps)."""
        if not self._stamps or not math.isfinite(self._stamps[-1]):
            return -math.inf
        return self._stamps[-1]

    def reset(self) -> None:
        """Forget all samples."""
        self._positions.clear()
        self._forces.clear()
        self._stamps.clear()

    def add(self, position: npt.ArrayLike, force: npt.ArrayLike,
            stamp: float | None = None) -> None:
        """
        Add one sample.

        Parameters
        ----------
        position : array_like, shape (2,)
            Absolute end-effector position [m].
        force : array_like, shape (2,)
            Force applied to the end effector [N] (sign as in ``estimate_stiffness``).
        stamp : float, optional
            Sample time [s]; required with ``max_age``; must not decrease.

        Raises
        ------
        ValueError
            On a wrong shape, NaN or inf, a missing stamp with ``max_age``, or a stamp older
            than the previous one. The sample is then not stored.

        """
        p = np.asarray(position, dtype=float)
        fv = np.asarray(force, dtype=float)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError(f'position must be a finite (2,) array [m], got {position!r}')
        if fv.shape != (2,) or not np.all(np.isfinite(fv)):
            raise ValueError(f'force must be a finite (2,) array [N], got {force!r}')
        if stamp is None:
            if self.max_age is not None:
                raise ValueError('stamp is required when max_age is set')
            stamp_value = math.nan
        else:
            stamp_value = float(stamp)
            if not math.isfinite(stamp_value):
                raise ValueError(f'stamp must be finite, got {stamp!r}')
            if self._stamps and stamp_value < self._stamps[-1]:
                raise ValueError(
                    f'stamp {stamp_value} is older than the previous sample '
                    f'({self._stamps[-1]}): out of order')
        self._positions.append((float(p[0]), float(p[1])))
        self._forces.append((float(fv[0]), float(fv[1])))
        self._stamps.append(stamp_value)

    def discard_newer_than(self, stamp: float) -> int:
        """
        Remove the newest samples whose stamp is later than ``stamp`` [s]; return how many.

        For a sample whose stamp turned out to be wrong (ahead of its stream): later samples
        with correct, earlier stamps could not be added after it.
        """
        removed = 0
        while self._stamps and self._stamps[-1] > stamp:
            self._stamps.pop()
            self._positions.pop()
            self._forces.pop()
            removed += 1
        return removed

    def _drop_older_than(self, limit: float) -> None:
        while self._stamps and self._stamps[0] < limit:
            self._stamps.popleft()
            self._positions.popleft()
            self._forces.popleft()

    def estimate(self, now: float | None = None) -> StiffnessEstimate:
        """
        Estimate K_c from the stored samples.

        Parameters
        ----------
        now : float, optional
            Current time [s]; with ``max_age``, samples older than ``now - max_age`` are
            dropped first. Defaults to the newest sample's stamp.

        Returns
        -------
        StiffnessEstimate
            As ``estimate_stiffness``.

        Raises
        ------
        ValueError
            When the stored samples are too few or do not excite both directions.

        """
        if self.max_age is not None and self._stamps:
            reference_time = self._stamps[-1] if now is None else float(now)
            self._drop_older_than(reference_time - self.max_age)
        n = len(self._positions)
        if n < 3:
            raise ValueError(f'need at least 3 samples to estimate, have {n}')
        options = dict(self.options)
        if self.forgetting is not None:
            ages = np.arange(n - 1, -1, -1, dtype=float)
            options['weights'] = self.forgetting ** ages
        return estimate_stiffness(np.array(self._positions), np.array(self._forces),
                                  self.equilibrium, **options)


def _symmetric_2x2(k: npt.ArrayLike, name: str) -> FloatArray:
    m = np.asarray(k, dtype=float)
    if m.shape != (2, 2):
        raise ValueError(f'{name} must have shape (2, 2), got {m.shape}')
    if not np.all(np.isfinite(m)):
        raise ValueError(f'{name} contains NaN or inf')
    if abs(m[0, 1] - m[1, 0]) > 1e-9 * max(np.abs(m).max(), 1e-300):
        raise ValueError(f'{name} must be symmetric, got {m.tolist()}')
    return 0.5 * (m + m.T)


def is_positive_definite(k: npt.ArrayLike) -> bool:
    """
    Return whether a symmetric 2x2 stiffness [N/m] has both eigenvalues > 0 (is a spring).

    Parameters
    ----------
    k : array_like, shape (2, 2)
        Symmetric stiffness matrix [N/m]; the upper triangle is used. NaN gives False.

    """
    m = np.asarray(k, dtype=float)
    if m.shape != (2, 2) or not np.all(np.isfinite(m)):
        return False
    # Sylvester's criterion on the upper triangle.
    return bool(m[0, 0] > 0.0 and m[0, 0] * m[1, 1] - m[0, 1] * m[0, 1] > 0.0)


def ellipse(k: npt.ArrayLike) -> tuple[FloatArray, float]:
    """
    Return the stiffness ellipse of a symmetric 2x2 matrix by eigen-decomposition.

    The ellipse's semi-axes are the stiffness eigenvalues (the stiffness [N/m] along the two
    principal directions, where a displacement produces a parallel force); the major axis points
    along the stiffest direction.

    Parameters
    ----------
    k : array_like, shape (2, 2)
        Symmetric stiffness matrix [N/m].

    Returns
    -------
    semi_axes : ndarray, shape (2,)
        Eigenvalues [N/m], largest (major axis) first. Non-positive values mean the matrix is not
        positive definite (not a physical spring).
    angle : float
        Orientation of the major axis from +X [rad], in (-pi/2, pi/2]; 0 for an isotropic
        matrix (a circle has no orientation).

    """
    m = _symmetric_2x2(k, 'k')
    eigenvalues, eigenvectors = np.linalg.eigh(m)
    semi_axes = eigenvalues[::-1].copy()
    if semi_axes[0] - semi_axes[1] <= _ISOTROPIC_GAP * max(np.abs(semi_axes).max(), 1e-300):
        return semi_axes, 0.0
    major = eigenvectors[:, 1]
    angle = math.atan2(major[1], major[0])
    # An axis is a direction modulo pi: fold into (-pi/2, pi/2].
    if angle <= -math.pi / 2:
        angle += math.pi
    elif angle > math.pi / 2:
        angle -= math.pi
    return semi_axes, angle


def _is_isotropic(k: FloatArray) -> bool:
    eigenvalues = np.linalg.eigvalsh(k)
    return bool(eigenvalues[1] - eigenvalues[0]
                <= _ISOTROPIC_GAP * max(np.abs(eigenvalues).max(), 1e-300))


def orientation_error(k_ref: npt.ArrayLike, k: npt.ArrayLike) -> float:
    """
    Return the angle between the major axes of two stiffness ellipses [deg].

    Parameters
    ----------
    k_ref : array_like, shape (2, 2)
        Reference (commanded) symmetric stiffness [N/m].
    k : array_like, shape (2, 2)
        Compared (estimated) symmetric stiffness [N/m].

    Returns
    -------
    float
        Angle in [0, 90] degrees (axes are directions modulo 180 degrees); NaN when either
        matrix is isotropic, since a circle has no orientation.

    """
    m_ref = _symmetric_2x2(k_ref, 'k_ref')
    m = _symmetric_2x2(k, 'k')
    if _is_isotropic(m_ref) or _is_isotropic(m):
        return float('nan')
    _, angle_ref = ellipse(m_ref)
    _, angle = ellipse(m)
    difference = abs(angle - angle_ref) % math.pi
    return math.degrees(min(difference, math.pi - difference))


def orientation_error_percent(k_ref: npt.ArrayLike, k: npt.ArrayLike) -> float:
    """
    Return the orientation error as the article reports it: angle / 180 deg * 100 [%].

    Parameters
    ----------
    k_ref : array_like, shape (2, 2)
        Reference (commanded) symmetric stiffness [N/m].
    k : array_like, shape (2, 2)
        Compared (estimated) symmetric stiffness [N/m].

    Returns
    -------
    float
        In [0, 50] %; NaN when either matrix is isotropic.

    """
    return orientation_error(k_ref, k) / 180.0 * 100.0


def relative_error(k_ref: npt.ArrayLike, k: npt.ArrayLike) -> float:
    """
    Return the relative Frobenius error ||k - k_ref||_F / ||k_ref||_F.

    Parameters
    ----------
    k_ref : array_like, shape (2, 2)
        Reference stiffness [N/m], not zero.
    k : array_like, shape (2, 2)
        Compared stiffness [N/m].

    Returns
    -------
    float
        Dimensionless error (0.02 is 2 %).

    """
    m_ref = np.asarray(k_ref, dtype=float)
    m = np.asarray(k, dtype=float)
    if m_ref.shape != (2, 2) or m.shape != (2, 2):
        raise ValueError(f'k_ref and k must have shape (2, 2), got {m_ref.shape} and {m.shape}')
    norm = np.linalg.norm(m_ref)
    if not math.isfinite(norm) or norm == 0.0:
        raise ValueError('k_ref must be finite and not zero')
    return float(np.linalg.norm(m - m_ref) / norm)
