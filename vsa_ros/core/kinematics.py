"""
Planar serial arm with variable stiffness joints (method.md eq. 7-10).

The arm is a chain of N revolute joints in the plane; joint i carries link i of length l_i. Each
joint is a variable stiffness actuator, so a configuration is a pair (q, k) of joint positions
[rad] and joint stiffnesses [N*m/rad]. The end-effector (EE) Cartesian stiffness follows from
eq. 10, K_c = (J K_j^-1 J^T)^-1.

Singular configurations
-----------------------
The Cartesian compliance C = J K_j^-1 J^T always exists (it is finite and positive
semi-definite). At a kinematic singularity (all Jacobian columns parallel, e.g. the stretched arm)
C has rank 1 and K_c is infinite along the singular direction. This module computes det(C) by the
Cauchy-Binet formula, det(C) = sum_{i<j} w_i w_j (J_i x J_j)^2 with w = 1/k, which has no
cancellation, so K_c = adj(C) / det(C) stays accurate arbitrarily close to the singularity.
`PlanarArm.cartesian_stiffness` raises `SingularConfigurationError` (a `ValueError`) when the
compliance is numerically singular, i.e. its eigenvalue ratio is below `rcond` (default 1e-12):
no finite K_c exists there, and a silent `inf` or a huge rounded number would corrupt callers'
arithmetic. Use `PlanarArm.cartesian_compliance` where a singular configuration is acceptable.

"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from vsa_ros.core.validators import finite_array

__all__ = ['DEFAULT_RCOND', 'forward_kinematics', 'PlanarArm', 'SingularConfigurationError']

FloatArray = npt.NDArray[np.float64]

#: Eigenvalue ratio of the compliance below which K_c is considered not to exist.
DEFAULT_RCOND = 1e-12
#: Default joint position limits [rad]: the qbmove active rotation of +-180 deg (method.md).
DEFAULT_JOINT_LIMITS = (-np.pi, np.pi)
#: Default joint stiffness limits [N*m/rad]: the qbmove Maker Pro range (method.md).
DEFAULT_STIFFNESS_LIMITS = (0.5, 13.0)


class SingularConfigurationError(ValueError):
    """
    Raised when the Cartesian stiffness does not exist (singular compliance).

    The configuration is a kinematic singularity: the compliance J K_j^-1 J^T is rank deficient
    and the stiffness along the singular direction is infinite.

    """


def forward_kinematics(link_lengths: FloatArray, q: FloatArray
                       ) -> tuple[FloatArray, FloatArray]:
    """
    Return the EE position and the position Jacobian (eq. 7-8), unchecked.

    For inner loops that have validated their input once (`PlanarArm.fk` and
    `PlanarArm.jacobian` check it on every call).

    Parameters
    ----------
    link_lengths : ndarray, shape (n,)
        Link lengths [m].
    q : ndarray, shape (n,)
        Joint positions [rad].

    Returns
    -------
    position : ndarray, shape (2,)
        EE position (x, y) [m].
    jacobian : ndarray, shape (2, n)
        dp/dq [m/rad].

    """
    # Absolute link angles are the cumulative joint sums (eq. 7-9); joint j moves every link
    # from j outwards, so column j of J is the reversed cumulative sum of the rotated link
    # vectors from j to the tip.
    phi = np.cumsum(q)
    lc = link_lengths * np.cos(phi)
    ls = link_lengths * np.sin(phi)
    jac = np.empty((2, q.shape[0]))
    jac[0] = -np.cumsum(ls[::-1])[::-1]
    jac[1] = np.cumsum(lc[::-1])[::-1]
    position = np.array([jac[1, 0], -jac[0, 0]])
    return position, jac


def _compliance(jac: FloatArray, w: FloatArray, iu: FloatArray, ju: FloatArray
                ) -> tuple[FloatArray, float]:
    """
    Return the Cartesian compliance C = J diag(w) J^T and its determinant, unchecked.

    Parameters
    ----------
    jac : ndarray, shape (2, n)
        Position Jacobian [m/rad].
    w : ndarray, shape (n,)
        Joint compliances 1/k [rad/(N*m)].
    iu, ju : ndarray, shape (n*(n-1)/2,)
        Index pairs i < j (np.triu_indices(n, 1)).

    Returns
    -------
    compliance : ndarray, shape (2, 2)
        C [m/N].
    det : float
        det(C) by Cauchy-Binet (no cancellation near singular configurations).

    """
    jw = jac * w
    compliance = jw @ jac.T
    cross = jac[0, iu] * jac[1, ju] - jac[0, ju] * jac[1, iu]
    det = float(np.dot(w[iu] * w[ju], cross * cross))
    return compliance, det


def _eigen_ratio(matrix: FloatArray, det: float) -> float:
    """
    Return lambda_min / lambda_max of a symmetric PSD 2x2 matrix with a given determinant.

    lambda_max is computed with no cancellation and lambda_min = det / lambda_max, so the ratio
    is accurate even when it is far below machine epsilon.

    """
    half_trace = 0.5 * (matrix[0, 0] + matrix[1, 1])
    half_diff = 0.5 * (matrix[0, 0] - matrix[1, 1])
    lam_max = half_trace + np.hypot(half_diff, matrix[0, 1])
    if not lam_max > 0.0:
        return 0.0
    return max(det, 0.0) / (lam_max * lam_max)


def _adjugate_inverse(matrix: FloatArray, det: float) -> FloatArray:
    """Return the inverse of a 2x2 matrix from its adjugate and a given determinant."""
    inv = np.empty((2, 2))
    inv[0, 0] = matrix[1, 1] / det
    inv[1, 1] = matrix[0, 0] / det
    inv[0, 1] = inv[1, 0] = -matrix[0, 1] / det
    return inv


def _limits(value: object, n: int, default: tuple[float, float], name: str) -> FloatArray:
    """Validate a per-joint sequence of (low, high) limits; return an (n, 2) array."""
    if value is None:
        return np.tile(np.asarray(default, dtype=float), (n, 1))
    try:
        limits = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f'{name} must be a sequence of (low, high) pairs') from exc
    if limits.shape != (n, 2):
        raise ValueError(f'{name} must have shape ({n}, 2), one (low, high) pair per joint; '
                         f'got shape {limits.shape}')
    if not np.all(np.isfinite(limits)):
        raise ValueError(f'{name} must be finite')
    if not np.all(limits[:, 0] < limits[:, 1]):
        raise ValueError(f'{name} must have low < high for every joint')
    return limits


class PlanarArm:
    """
    Planar N-link arm whose joints are variable stiffness actuators (method.md eq. 7-10).

    Parameters
    ----------
    link_lengths : sequence of float, shape (n_joints,)
        Link lengths [m], all positive; any number of links >= 1.
    joint_limits : sequence of (low, high), shape (n_joints, 2), optional
        Joint position limits [rad]; default +-pi (the qbmove active rotation of +-180 deg).
    stiffness_limits : sequence of (low, high), shape (n_joints, 2), optional
        Joint stiffness limits [N*m/rad], low > 0; default (0.5, 13) (qbmove Maker Pro).

    """

    def __init__(self, link_lengths: Sequence[float] | npt.ArrayLike,
                 joint_limits: Sequence[Sequence[float]] | npt.ArrayLike | None = None,
                 stiffness_limits: Sequence[Sequence[float]] | npt.ArrayLike | None = None
                 ) -> None:
        try:
            lengths = np.array(link_lengths, dtype=float)
        except (TypeError, ValueError) as exc:
            raise TypeError('link_lengths must be a sequence of numbers') from exc
        if lengths.ndim != 1 or lengths.shape[0] < 1:
            raise ValueError('link_lengths must be a non-empty 1-D sequence, shape (n_joints,); '
                             f'got shape {lengths.shape}')
        if not np.all(np.isfinite(lengths)) or not np.all(lengths > 0.0):
            raise ValueError('link_lengths must be finite and positive [m]')
        n = lengths.shape[0]
        self._lengths = lengths
        self._joint_limits = _limits(joint_limits, n, DEFAULT_JOINT_LIMITS, 'joint_limits')
        self._stiffness_limits = _limits(stiffness_limits, n, DEFAULT_STIFFNESS_LIMITS,
                                         'stiffness_limits')
        if not np.all(self._stiffness_limits[:, 0] > 0.0):
            raise ValueError('stiffness_limits must have low > 0 [N*m/rad]')
        for array in (self._lengths, self._joint_limits, self._stiffness_limits):
            array.flags.writeable = False
        self._iu, self._ju = np.triu_indices(n, 1)

    # -- properties -------------------------------------------------------------------------

    @property
    def n_joints(self) -> int:
        """Return the number of joints (= links)."""
        return int(self._lengths.shape[0])

    @property
    def link_lengths(self) -> FloatArray:
        """Link lengths [m], shape (n_joints,), read-only."""
        return self._lengths

    @property
    def joint_limits(self) -> FloatArray:
        """Joint position limits [rad], shape (n_joints, 2) of (low, high), read-only."""
        return self._joint_limits

    @property
    def stiffness_limits(self) -> FloatArray:
        """Joint stiffness limits [N*m/rad], shape (n_joints, 2) of (low, high), read-only."""
        return self._stiffness_limits

    @property
    def max_reach(self) -> float:
        """Outer radius of the workspace [m]: the sum of the link lengths."""
        return float(np.sum(self._lengths))

    @property
    def min_reach(self) -> float:
        """
        Inner radius of the workspace [m], ignoring joint limits.

        With unlimited joints the reachable set is the annulus min_reach <= |p| <= max_reach,
        where min_reach = max(0, 2 max(l) - sum(l)) (the longest link folded back on the rest).

        """
        return float(max(0.0, 2.0 * np.max(self._lengths) - np.sum(self._lengths)))

    # -- validation -------------------------------------------------------------------------

    def _vector(self, value: npt.ArrayLike, name: str) -> FloatArray:
        return finite_array(value, name, (self.n_joints,))

    def _stiffness_vector(self, k: npt.ArrayLike) -> FloatArray:
        array = self._vector(k, 'k')
        if not np.all(array > 0.0):
            raise ValueError('k must be positive [N*m/rad]')
        return array

    # -- kinematics (eq. 7-9) ---------------------------------------------------------------

    def fk(self, q: npt.ArrayLike) -> FloatArray:
        """
        Return the EE position (eq. 7-8).

        Parameters
        ----------
        q : array_like, shape (n_joints,)
            Joint positions [rad].

        Returns
        -------
        ndarray, shape (2,)
            (x, y) [m]; unpacks as ``x, y = arm.fk(q)``.

        """
        q = self._vector(q, 'q')
        phi = np.cumsum(q)
        return np.array([np.dot(self._lengths, np.cos(phi)),
                         np.dot(self._lengths, np.sin(phi))])

    def orientation(self, q: npt.ArrayLike) -> float:
        """
        Return the EE orientation theta = sum(q) (eq. 9).

        Parameters
        ----------
        q : array_like, shape (n_joints,)
            Joint positions [rad].

        Returns
        -------
        float
            Orientation of the last link [rad], not wrapped.

        """
        return float(np.sum(self._vector(q, 'q')))

    def joint_positions(self, q: npt.ArrayLike) -> FloatArray:
        """
        Return the positions of the base, every joint and the EE.

        Parameters
        ----------
        q : array_like, shape (n_joints,)
            Joint positions [rad].

        Returns
        -------
        ndarray, shape (n_joints + 1, 2)
            Row 0 is the base (0, 0), row i the origin of link i + 1, the last row the EE [m].

        """
        q = self._vector(q, 'q')
        phi = np.cumsum(q)
        points = np.zeros((self.n_joints + 1, 2))
        points[1:, 0] = np.cumsum(self._lengths * np.cos(phi))
        points[1:, 1] = np.cumsum(self._lengths * np.sin(phi))
        return points

    def jacobian(self, q: npt.ArrayLike) -> FloatArray:
        """
        Return the 2xN position Jacobian of eq. 7-8 at q.

        Parameters
        ----------
        q : array_like, shape (n_joints,)
            Joint positions [rad].

        Returns
        -------
        ndarray, shape (2, n_joints)
            d(x, y)/dq [m/rad].

        """
        return forward_kinematics(self._lengths, self._vector(q, 'q'))[1]

    def in_workspace(self, position: npt.ArrayLike, tol: float = 0.0) -> bool:
        """
        Return whether a position lies in the workspace annulus (joint limits ignored).

        Parameters
        ----------
        position : array_like, shape (2,)
            (x, y) [m].
        tol : float
            Slack on both radii [m].

        """
        p = np.asarray(position, dtype=float)
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise ValueError('position must be a finite (x, y) pair, shape (2,)')
        radius = float(np.hypot(p[0], p[1]))
        return self.min_reach - tol <= radius <= self.max_reach + tol

    # -- stiffness (eq. 10) -----------------------------------------------------------------

    def cartesian_compliance(self, q: npt.ArrayLike, k: npt.ArrayLike) -> FloatArray:
        """
        Return the EE Cartesian compliance C = J K_j^-1 J^T (the inverse of eq. 10).

        Always finite; rank deficient at singular configurations.

        Parameters
        ----------
        q : array_like, shape (n_joints,)
            Joint positions [rad].
        k : array_like, shape (n_joints,)
            Joint stiffnesses [N*m/rad], positive.

        Returns
        -------
        ndarray, shape (2, 2)
            Symmetric positive semi-definite compliance [m/N].

        """
        q = self._vector(q, 'q')
        k = self._stiffness_vector(k)
        jac = forward_kinematics(self._lengths, q)[1]
        return _compliance(jac, 1.0 / k, self._iu, self._ju)[0]

    def compliance_ratio(self, q: npt.ArrayLike, k: npt.ArrayLike) -> float:
        """
        Return lambda_min / lambda_max of the Cartesian compliance (0 when singular).

        The measure `cartesian_stiffness` compares with ``rcond``, accurate far below machine
        epsilon.

        Parameters
        ----------
        q : array_like, shape (n_joints,)
            Joint positions [rad].
        k : array_like, shape (n_joints,)
            Joint stiffnesses [N*m/rad], positive.

        """
        q = self._vector(q, 'q')
        k = self._stiffness_vector(k)
        jac = forward_kinematics(self._lengths, q)[1]
        return _eigen_ratio(*_compliance(jac, 1.0 / k, self._iu, self._ju))

    def cartesian_stiffness(self, q: npt.ArrayLike, k: npt.ArrayLike,
                            rcond: float = DEFAULT_RCOND) -> FloatArray:
        """
        Return the EE Cartesian stiffness K_c = (J K_j^-1 J^T)^-1 (eq. 10).

        Parameters
        ----------
        q : array_like, shape (n_joints,)
            Joint positions [rad].
        k : array_like, shape (n_joints,)
            Joint stiffnesses [N*m/rad], positive.
        rcond : float
            Smallest accepted eigenvalue ratio of the compliance.

        Returns
        -------
        ndarray, shape (2, 2)
            Symmetric positive definite stiffness [N/m]; [0, 0] is along X, [1, 1] along Y,
            [0, 1] the coupling.

        Raises
        ------
        SingularConfigurationError
            If the compliance's eigenvalue ratio is <= rcond (a kinematic singularity, where
            K_c is infinite along one direction); always for a one-link arm.

        """
        q = self._vector(q, 'q')
        k = self._stiffness_vector(k)
        jac = forward_kinematics(self._lengths, q)[1]
        compliance, det = _compliance(jac, 1.0 / k, self._iu, self._ju)
        ratio = _eigen_ratio(compliance, det)
        if not ratio > rcond:
            raise SingularConfigurationError(
                f'q is a singular configuration (compliance eigenvalue ratio {ratio:.3g} <= '
                f'rcond {rcond:.3g}): the Cartesian stiffness is infinite along one direction')
        return _adjugate_inverse(compliance, det)

    def compliance_derivatives(self, q: npt.ArrayLike, k: npt.ArrayLike
                               ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """
        Return the compliance and its analytic derivatives.

        Parameters
        ----------
        q : array_like, shape (n_joints,)
            Joint positions [rad].
        k : array_like, shape (n_joints,)
            Joint stiffnesses [N*m/rad], positive.

        Returns
        -------
        compliance : ndarray, shape (2, 2)
            C [m/N].
        d_dq : ndarray, shape (n_joints, 2, 2)
            dC/dq_m [m/(N*rad)].
        d_dk : ndarray, shape (n_joints, 2, 2)
            dC/dk_m [(m/N) / (N*m/rad)].

        """
        q = self._vector(q, 'q')
        k = self._stiffness_vector(k)
        w = 1.0 / k
        jac = forward_kinematics(self._lengths, q)[1]
        compliance = (jac * w) @ jac.T
        # dC/dk_j = -w_j^2 J_j J_j^T.
        d_dk = -(w * w)[:, None, None] * jac.T[:, :, None] * jac.T[:, None, :]
        # dJ_j/dq_m = R J_max(j,m) with R the +90 deg rotation, so dC/dq_m = M_m + M_m^T with
        # M_m = R J_m (sum_{j<m} w_j J_j)^T + sum_{j>=m} w_j R J_j J_j^T.
        rot = np.vstack((-jac[1], jac[0]))
        before = np.cumsum(jac * w, axis=1) - jac * w
        outer = w[:, None, None] * rot.T[:, :, None] * jac.T[:, None, :]
        tail = np.cumsum(outer[::-1], axis=0)[::-1]
        m_term = rot.T[:, :, None] * before.T[:, None, :] + tail
        d_dq = m_term + np.transpose(m_term, (0, 2, 1))
        return compliance, d_dq, d_dk

    def stiffness_derivatives(self, q: npt.ArrayLike, k: npt.ArrayLike,
                              rcond: float = DEFAULT_RCOND
                              ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """
        Return K_c (eq. 10) and its analytic derivatives, dK = -K dC K.

        Parameters
        ----------
        q : array_like, shape (n_joints,)
            Joint positions [rad].
        k : array_like, shape (n_joints,)
            Joint stiffnesses [N*m/rad], positive.
        rcond : float
            As for `cartesian_stiffness`.

        Returns
        -------
        stiffness : ndarray, shape (2, 2)
            K_c [N/m].
        d_dq : ndarray, shape (n_joints, 2, 2)
            dK_c/dq_m [N/(m*rad)].
        d_dk : ndarray, shape (n_joints, 2, 2)
            dK_c/dk_m [(N/m) / (N*m/rad)].

        Raises
        ------
        SingularConfigurationError
            As for `cartesian_stiffness`.

        """
        stiffness = self.cartesian_stiffness(q, k, rcond=rcond)
        _, dc_dq, dc_dk = self.compliance_derivatives(q, k)
        d_dq = -np.einsum('ab,nbc,cd->nad', stiffness, dc_dq, stiffness)
        d_dk = -np.einsum('ab,nbc,cd->nad', stiffness, dc_dk, stiffness)
        return stiffness, d_dq, d_dk
