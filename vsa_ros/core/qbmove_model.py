"""
Antagonistic static model of a qbmove VSA and its analytic inverse.

The model is method.md eq. (4)-(5) generalised to two different springs (qbmove-protocol.md §7):
motor i pulls the output shaft through a non-linear spring whose restoring torque on the shaft is

    tau_i = -k_i sinh(a_i (x - q_i))                                        [N*m]

with x the shaft position and q_i the motor position [rad]. The shaft is at equilibrium where
tau_1 + tau_2 + tau_ext = 0, so for two equal springs and no load x_e = (q1 + q2) / 2 (eq. 4).
The joint stiffness is S = -d(tau_1 + tau_2)/dx = sum_i a_i k_i cosh(a_i (x - q_i)) (eq. 5).

Sign convention of the motors (the official ROS driver's, qbmove-protocol.md §3.4):
q1 = x + p1, q2 = x - p2 with p1, p2 >= 0, so the preset (co-contraction) is (q1 - q2) / 2.
For equal springs p1 = p2 = p and 2 a k cosh(a p) = S, i.e. p = arccosh(S / (2 a k)) / a.

Limits (defaults, all constructor parameters):

- ``max_preset`` = 0.65 rad. With the nominal springs (a = 6.8465 rad^-1, k = 0.0223 N*m) the
  stiffness range is then [2 a k, 2 a k cosh(0.65 a)] = [0.305, 13.08] N*m/rad, which contains the
  article's 0.5..13 N*m/rad (method.md). 0.65 rad is 3390 wire ticks at res = 1, above the
  firmware's default calibrated max_stiffness (3000 wire ticks = 0.575 rad -> 7.8 N*m/rad,
  exported as ``FIRMWARE_MAX_PRESET``) and below the Simulink cap of 4000 ticks (§3.4, §7). The
  firmware's max_stiffness only bounds CMD_SET_POS_STIFF; motor references sent with SET_INPUTS
  are bounded only by the position limits, so the larger preset is reachable.
- ``max_deflection`` = 0.8 rad per spring, where third-party simulators saturate the springs (§7).
- ``motor_limits`` = +-2.876 rad, the firmware software limits (§3.2).

The inverse first clamps the position into the motor limits, then the stiffness into what the
springs can give at that position; both clamps are reported.

"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Callable, Iterator

import numpy as np
import numpy.typing as npt

from vsa_ros.core.validators import finite_array, positive

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike

#: Nominal spring exponent of method.md eq. (5) [rad^-1].
DEFAULT_A = 6.8465
#: Nominal spring torque scale of method.md eq. (5) [N*m].
DEFAULT_K = 0.0223
#: Motor software limit of the firmware, +-30000 internal ticks = +-164.8 deg = +-2.876 rad
#: (qbmove-protocol.md §3.2, §7 "Ranges") [rad]: the package's one motor limit (the model's
#: default and the driver's default clamp).  2.876 rad is 14999 wire ticks at res = 1, one
#: inside the firmware's own 15000 (2.87621 rad).
MOTOR_LIMIT = 2.876
#: Encoder magnitude beyond which the firmware refuses activation: 26000 internal ticks of 65536
#: per turn, about 142.8 deg (qbmove-protocol.md §2 notes, §7 "Ranges", §8.9) [rad].
ACTIVATION_LIMIT = 26000 * 2.0 * math.pi / 65536
#: Default calibrated max_stiffness, 3000 wire ticks at res = 1 (qbmove-protocol.md §3.4) [rad].
FIRMWARE_MAX_PRESET = 3000 * math.pi / 16384
#: Default preset limit of the model: reaches 13 N*m/rad with the nominal springs [rad].
DEFAULT_MAX_PRESET = 0.65
#: Deflection at which simulated springs saturate (qbmove-protocol.md §7) [rad].
DEFAULT_MAX_DEFLECTION = 0.8

_TOL = 1e-12
_MAX_ITER = 100


@dataclass(frozen=True)
class SpringParameters:
    """
    Parameters of one qbmove spring, tau = -k sinh(a delta) (method.md eq. 5).

    The one spring type of the package (model, observer and simulator). Sign convention:
    ``torque`` is the spring's restoring torque on the shaft at deflection delta = x - q (the
    shaft angle minus the motor angle); the motor feels its opposite.

    Parameters
    ----------
    k : float
        Torque scale [N*m], > 0.
    a : float
        Exponent [rad^-1], > 0.

    """

    k: float = DEFAULT_K
    a: float = DEFAULT_A

    def __post_init__(self) -> None:
        for name in ('k', 'a'):
            object.__setattr__(self, name, positive(getattr(self, name), name))

    def torque(self, deflection: ArrayLike) -> FloatArray:
        """
        Return the restoring torque -k sinh(a delta) [N*m] at deflection delta = x - q [rad].

        Parameters
        ----------
        deflection : array_like, any shape
            Spring deflection x - q [rad].

        """
        return -self.k * np.sinh(self.a * np.asarray(deflection, dtype=np.float64))

    def stiffness(self, deflection: ArrayLike) -> FloatArray:
        """
        Return the spring stiffness a k cosh(a delta) [N*m/rad] at deflection delta [rad].

        Parameters
        ----------
        deflection : array_like, any shape
            Spring deflection x - q [rad].

        """
        return self.a * self.k * np.cosh(self.a * np.asarray(deflection, dtype=np.float64))

    def scalar_torque(self, deflection: float) -> float:
        """
        Return ``torque`` for one float deflection [rad], by ``math`` [N*m].

        For a simulator's inner loop: several times faster than numpy on a scalar.
        """
        return -self.k * math.sinh(self.a * deflection)

    def scalar_stiffness(self, deflection: float) -> float:
        """Return ``stiffness`` for one float deflection [rad], by ``math`` [N*m/rad]."""
        return self.a * self.k * math.cosh(self.a * deflection)

    def scaled(self, k_factor: float = 1.0, a_factor: float = 1.0) -> SpringParameters:
        """
        Return a copy with k and a multiplied by the given factors (e.g. wear, asymmetry).

        Parameters
        ----------
        k_factor : float
            Factor on k, > 0.
        a_factor : float
            Factor on a, > 0.

        """
        return SpringParameters(k=self.k * k_factor, a=self.a * a_factor)


@dataclass(frozen=True)
class InverseResult:
    """
    Motor references for a (position, stiffness) request, with what was actually achievable.

    Iterating yields ``(q1, q2)`` so ``q1, q2 = model.inverse(x, s)`` works.

    Attributes
    ----------
    q1, q2 : ndarray or float
        Motor references [rad], shaped like the broadcast inputs.
    position : ndarray or float
        Shaft position the references give (the request, clamped) [rad].
    stiffness : ndarray or float
        Joint stiffness the references give (the request, clamped) [N*m/rad].
    position_clamped, stiffness_clamped : ndarray or bool
        Whether that part of the request was outside the reachable range.
    clamped : ndarray or bool
        ``position_clamped | stiffness_clamped``.
    success : bool
        Whether every internal solve converged.
    message : str
        Human-readable summary.

    """

    q1: FloatArray
    q2: FloatArray
    position: FloatArray
    stiffness: FloatArray
    position_clamped: npt.NDArray[np.bool_]
    stiffness_clamped: npt.NDArray[np.bool_]
    clamped: npt.NDArray[np.bool_]
    success: bool
    message: str

    def __iter__(self) -> Iterator[FloatArray]:
        """Yield q1 then q2."""
        yield self.q1
        yield self.q2


def _out(array: npt.NDArray) -> npt.NDArray:
    # 0-d results become numpy scalars, so scalar in gives scalar out.
    return array[()] if array.ndim == 0 else array


def solve_increasing(func: Callable[[FloatArray], tuple[FloatArray, FloatArray]],
                     low: FloatArray, high: FloatArray, tol: float = _TOL,
                     max_iter: int = _MAX_ITER,
                     start: FloatArray | None = None) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """
    Find the root of an increasing function in [low, high] elementwise (safeguarded Newton).

    Newton steps that leave the current bracket are replaced by bisection, so the solve is as
    robust as bisection and converges quadratically near the root.

    Parameters
    ----------
    func : callable
        ``func(z) -> (value, derivative)`` for an array z, elementwise, increasing in z.
    low, high : ndarray, shape (n,)
        Bracket with func(low) <= 0 <= func(high).
    tol : float
        Absolute tolerance on z.
    max_iter : int
        Iteration limit.
    start : ndarray, shape (n,), optional
        Initial guess (clipped into the bracket); the bracket's midpoint by default.

    Returns
    -------
    root : ndarray, shape (n,)
    converged : ndarray of bool, shape (n,)

    """
    low = np.array(low, dtype=np.float64)
    high = np.array(high, dtype=np.float64)
    z = 0.5 * (low + high) if start is None else np.clip(start, low, high)
    if z.size == 1:
        return _solve_one(func, float(low.flat[0]), float(high.flat[0]), float(z.flat[0]), tol,
                          max_iter, z.shape)
    converged = np.zeros(z.shape, dtype=bool)
    for _ in range(max_iter):
        value, slope = func(z)
        converged |= value == 0.0
        low = np.where(value < 0.0, z, low)
        high = np.where(value > 0.0, z, high)
        with np.errstate(divide='ignore', invalid='ignore'):
            newton = z - value / slope
        bad = ~np.isfinite(newton) | (newton <= low) | (newton >= high)
        z_next = np.where(bad, 0.5 * (low + high), newton)
        z_next = np.where(converged, z, z_next)
        converged |= (np.abs(z_next - z) <= tol) | (high - low <= tol)
        z = z_next
        if np.all(converged):
            break
    return z, converged


def _solve_one(func: Callable[[FloatArray], tuple[FloatArray, FloatArray]], low: float,
               high: float, z: float, tol: float, max_iter: int,
               shape: tuple[int, ...]) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    # solve_increasing for one element, on Python floats: the same steps in the same order,
    # so the same numbers (float arithmetic is numpy's; func keeps its ufuncs), at a fifth of
    # the cost of the ~25 numpy calls per iteration on one-element arrays (the controller's
    # inverse solves one request at a time).
    converged = False
    for _ in range(max_iter):
        value, slope = func(np.float64(z))
        value = np.asarray(value).item()
        slope = np.asarray(slope).item()
        converged = converged or value == 0.0
        if value < 0.0:
            low = z
        if value > 0.0:
            high = z
        # slope 0 makes numpy's Newton step inf or NaN: bisection, as below.
        newton = z - value / slope if slope != 0.0 else math.nan
        bad = not math.isfinite(newton) or newton <= low or newton >= high
        z_next = 0.5 * (low + high) if bad else newton
        if converged:
            z_next = z
        converged = converged or abs(z_next - z) <= tol or high - low <= tol
        z = z_next
        if converged:
            break
    return np.full(shape, z), np.full(shape, converged)


class QbmoveModel:
    """
    Static model of one qbmove with two (possibly different) springs, eq. (4)-(5).

    Parameters
    ----------
    spring1, spring2 : SpringParameters
        The springs between motor 1 / motor 2 and the shaft.
    max_preset : float
        Largest co-contraction (q1 - q2) / 2 the inverse may command [rad].
    max_deflection : float
        Largest deflection |x - q_i| of either spring the inverse may command [rad].
    motor_limits : tuple of float
        (low, high) motor position limits [rad].

    """

    def __init__(self, spring1: SpringParameters | None = None,
                 spring2: SpringParameters | None = None,
                 max_preset: float = DEFAULT_MAX_PRESET,
                 max_deflection: float = DEFAULT_MAX_DEFLECTION,
                 motor_limits: tuple[float, float] = (-MOTOR_LIMIT, MOTOR_LIMIT)) -> None:
        spring1 = SpringParameters() if spring1 is None else spring1
        spring2 = SpringParameters() if spring2 is None else spring2
        for name, spring in (('spring1', spring1), ('spring2', spring2)):
            if not isinstance(spring, SpringParameters):
                raise TypeError(f'{name} must be SpringParameters, got {type(spring).__name__}')
        for name, value in (('max_preset', max_preset), ('max_deflection', max_deflection)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        limits = tuple(float(v) for v in motor_limits)
        if len(limits) != 2 or not all(math.isfinite(v) for v in limits) or \
                not limits[0] < limits[1]:
            raise ValueError(f'motor_limits must be (low, high) with low < high, got '
                             f'{motor_limits!r}')
        self.spring1 = spring1
        self.spring2 = spring2
        self.max_preset = float(max_preset)
        self.max_deflection = float(max_deflection)
        self.motor_limits = limits
        # Results that depend on the parameters only, or on a few recent scalar requests; each
        # is stored with the parameters it was computed for (they are public attributes).
        self._preset_cache: tuple[tuple[object, ...], float] | None = None
        # (Immutable tuples, replaced whole: a thread that learns and one that commands may
        # share a model.)
        self._recent: tuple[tuple[object, ...],
                            tuple[tuple[tuple[float, float], InverseResult], ...]] = ((), ())

    def __repr__(self) -> str:
        return (f'QbmoveModel({self.spring1!r}, {self.spring2!r}, max_preset={self.max_preset}, '
                f'max_deflection={self.max_deflection}, motor_limits={self.motor_limits})')

    @property
    def symmetric(self) -> bool:
        """Whether both springs are equal (closed-form equilibrium and inverse)."""
        return self.spring1 == self.spring2

    # -- forward model ---------------------------------------------------------------------------

    def spring_torques(self, x: ArrayLike, q1: ArrayLike,
                       q2: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """
        Return each spring's restoring torque on the shaft (tau_1, tau_2) [N*m].

        Parameters
        ----------
        x, q1, q2 : array_like, broadcastable
            Shaft and motor positions [rad].

        """
        x, q1, q2 = np.broadcast_arrays(finite_array(x, 'x'), finite_array(q1, 'q1'),
                                        finite_array(q2, 'q2'))
        return _out(self.spring1.torque(x - q1)), _out(self.spring2.torque(x - q2))

    def torque(self, x: ArrayLike, q1: ArrayLike, q2: ArrayLike) -> FloatArray:
        """
        Return the total spring torque on the shaft tau_1 + tau_2 [N*m].

        Parameters
        ----------
        x, q1, q2 : array_like, broadcastable
            Shaft and motor positions [rad].

        """
        tau1, tau2 = self.spring_torques(x, q1, q2)
        return _out(np.asarray(tau1 + tau2))

    def stiffness(self, x: ArrayLike, q1: ArrayLike, q2: ArrayLike) -> FloatArray:
        """
        Return the joint stiffness sum_i a_i k_i cosh(a_i (x - q_i)), eq. (5) [N*m/rad].

        Parameters
        ----------
        x, q1, q2 : array_like, broadcastable
            Shaft and motor positions [rad].

        """
        if type(x) is float and type(q1) is float and type(q2) is float and \
                math.isfinite(x) and math.isfinite(q1) and math.isfinite(q2):
            # Three floats (the observer's call every sample): the same sums and ufuncs on
            # scalars, without the broadcast (a tenth of the cost).
            return self.spring1.stiffness(x - q1) + self.spring2.stiffness(x - q2)
        x, q1, q2 = np.broadcast_arrays(finite_array(x, 'x'), finite_array(q1, 'q1'),
                                        finite_array(q2, 'q2'))
        return _out(self.spring1.stiffness(x - q1) + self.spring2.stiffness(x - q2))

    def equilibrium(self, q1: ArrayLike, q2: ArrayLike, tau_ext: ArrayLike = 0.0) -> FloatArray:
        """
        Return the shaft position where tau_1 + tau_2 + tau_ext = 0, eq. (4) [rad].

        Closed form for equal springs: x = m + asinh(tau_ext / (2 k cosh(a p))) / a with
        m = (q1 + q2) / 2 and p = (q1 - q2) / 2; a safeguarded Newton solve otherwise.

        Parameters
        ----------
        q1, q2 : array_like, broadcastable
            Motor positions [rad].
        tau_ext : array_like, broadcastable
            External torque on the shaft [N*m] (positive pushes x up).

        """
        q1, q2, tau = np.broadcast_arrays(finite_array(q1, 'q1'), finite_array(q2, 'q2'),
                                          finite_array(tau_ext, 'tau_ext'))
        s1, s2 = self.spring1, self.spring2
        if self.symmetric:
            # sinh(A) + sinh(B) = 2 sinh((A + B) / 2) cosh((A - B) / 2).
            mean = 0.5 * (q1 + q2)
            half = 0.5 * (q1 - q2)
            return _out(mean + np.arcsinh(tau / (2.0 * s1.k * np.cosh(s1.a * half))) / s1.a)
        shape = q1.shape
        q1, q2, tau = q1.ravel(), q2.ravel(), tau.ravel()

        def residual(x: FloatArray) -> tuple[FloatArray, FloatArray]:
            value = s1.k * np.sinh(s1.a * (x - q1)) + s2.k * np.sinh(s2.a * (x - q2)) - tau
            return value, s1.stiffness(x - q1) + s2.stiffness(x - q2)

        # Where both springs give at most tau / 2 the sum is <= tau, and vice versa.
        x1 = q1 + np.arcsinh(0.5 * tau / s1.k) / s1.a
        x2 = q2 + np.arcsinh(0.5 * tau / s2.k) / s2.a
        root, _ = solve_increasing(residual, np.minimum(x1, x2), np.maximum(x1, x2))
        return _out(root.reshape(shape))

    # -- inverse model ---------------------------------------------------------------------------

    def _spring2_deflection(self, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        # Unloaded balance k1 sinh(a1 u) = k2 sinh(a2 d2), with u = q1 - x and d2 = x - q2.
        s1, s2 = self.spring1, self.spring2
        d2 = np.arcsinh(s1.k / s2.k * np.sinh(s1.a * u)) / s2.a
        dd2 = s1.a * s1.k * np.cosh(s1.a * u) / (s2.a * s2.k * np.cosh(s2.a * d2))
        return d2, dd2

    def _stiffness_of_u(self, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        # _spring2_deflection and the springs' stiffness() inline: each sinh and cosh is
        # computed once (the same expressions, so the same numbers, with 5 ufuncs instead of 9).
        s1, s2 = self.spring1, self.spring2
        a1u = s1.a * np.asarray(u, dtype=np.float64)
        sinh1 = np.sinh(a1u)
        d2 = np.arcsinh(s1.k / s2.k * sinh1) / s2.a
        a2d2 = s2.a * d2
        stiff1 = s1.a * s1.k * np.cosh(a1u)
        stiff2 = s2.a * s2.k * np.cosh(a2d2)
        dd2 = stiff1 / stiff2
        value = stiff1 + stiff2
        slope = s1.a ** 2 * s1.k * sinh1 + s2.a ** 2 * s2.k * np.sinh(a2d2) * dd2
        return value, slope

    def _max_u(self, x: FloatArray) -> FloatArray:
        # The largest spring-1 deflection u = q1 - x allowed at shaft position x; every limit is
        # monotone in u, so each gives an upper bound and the smallest one binds.
        s1, s2 = self.spring1, self.spring2
        low, high = self.motor_limits

        def u_for_d2(d2: FloatArray) -> FloatArray:
            return np.arcsinh(s2.k / s1.k * np.sinh(s2.a * d2)) / s1.a

        bounds = [np.full(x.shape, self.max_deflection),
                  u_for_d2(np.full(x.shape, self.max_deflection)),
                  np.maximum(high - x, 0.0),
                  u_for_d2(np.maximum(x - low, 0.0))]
        if self.symmetric:
            bounds.append(np.full(x.shape, self.max_preset))
        else:
            bounds.append(np.full(x.shape, self._preset_bound()))
        return np.min(np.stack(bounds), axis=0)

    def _preset_bound(self) -> float:
        # The u where the preset (u + d2) / 2 reaches max_preset: independent of x, so solved
        # once per set of parameters (the same solve for every element as before: same value).
        params = (self.spring1, self.spring2, self.max_preset)
        if self._preset_cache is None or self._preset_cache[0] != params:
            def preset_residual(u: FloatArray) -> tuple[FloatArray, FloatArray]:
                d2, dd2 = self._spring2_deflection(u)
                return u + d2 - 2.0 * self.max_preset, 1.0 + dd2

            u_preset, _ = solve_increasing(preset_residual, np.zeros(1),
                                           np.full(1, 2.0 * self.max_preset),
                                           start=np.full(1, self.max_preset))
            self._preset_cache = (params, float(u_preset[0]))
        return self._preset_cache[1]

    def stiffness_range(self, x: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """
        Return the (min, max) unloaded joint stiffness reachable at shaft position x [N*m/rad].

        The minimum a1 k1 + a2 k2 is at zero co-contraction; the maximum is where the first of
        max_preset, max_deflection or the motor limits binds. Positions outside the motor limits
        are clamped first.

        Parameters
        ----------
        x : array_like, any shape
            Shaft position [rad].

        """
        x = np.clip(finite_array(x, 'x'), *self.motor_limits)
        shape = x.shape
        u_max = self._max_u(x.ravel())
        s_max, _ = self._stiffness_of_u(u_max)
        s_min = np.full(shape, self.spring1.a * self.spring1.k + self.spring2.a * self.spring2.k)
        return _out(s_min), _out(s_max.reshape(shape))

    def inverse(self, position: ArrayLike, stiffness: ArrayLike) -> InverseResult:
        """
        Return motor references giving shaft ``position`` and joint ``stiffness`` unloaded.

        Solves the unloaded equilibrium (tau_1 + tau_2 = 0) and eq. (5) for (q1, q2). Equal
        springs: q1 = x + p, q2 = x - p, p = arccosh(S / (2 a k)) / a. Different springs: a 1-D
        safeguarded Newton solve on u = q1 - x, with the spring-2 deflection from the balance.

        Parameters
        ----------
        position : array_like, broadcastable
            Requested shaft position [rad]; clamped into the motor limits.
        stiffness : array_like, broadcastable
            Requested joint stiffness [N*m/rad]; clamped into ``stiffness_range(position)``.

        Returns
        -------
        InverseResult
            Motor references, the achieved position and stiffness and the clamp flags.

        """
        # A controller at rest asks for the same scalar request cycle after cycle, and learning
        # a sample asks twice: the last few results are kept (exact float keys; no zeros, whose
        # sign would be lost in the key).
        params = (self.spring1, self.spring2, self.max_preset, self.max_deflection,
                  self.motor_limits)
        key = None
        if type(position) is float and type(stiffness) is float and position and stiffness:
            key = (position, stiffness)
            kept, entries = self._recent
            if kept == params:
                for request, hit in entries:
                    if request == key:
                        return hit
            else:
                entries = ()
        result = self._inverse(position, stiffness)
        if key is not None:
            self._recent = (params, ((key, result),) + entries[:3])
        return result

    def _inverse(self, position: ArrayLike, stiffness: ArrayLike) -> InverseResult:
        x_req, s_req = np.broadcast_arrays(finite_array(position, 'position'),
                                           finite_array(stiffness, 'stiffness'))
        shape = x_req.shape
        x_req, s_req = x_req.ravel(), s_req.ravel()
        x = np.clip(x_req, *self.motor_limits)
        u_max = self._max_u(x)
        s_max, _ = self._stiffness_of_u(u_max)
        s_min = self.spring1.a * self.spring1.k + self.spring2.a * self.spring2.k
        s = np.clip(s_req, s_min, s_max)
        position_clamped = x != x_req
        # A tiny tolerance so a round trip through stiffness() is not reported as clamped.
        stiffness_clamped = (s_req < s_min * (1 - 1e-12)) | (s_req > s_max * (1 + 1e-12))
        if self.symmetric:
            sp = self.spring1
            u = np.minimum(np.arccosh(np.maximum(s / (2.0 * sp.a * sp.k), 1.0)) / sp.a, u_max)
            d2 = u
            converged = np.ones(shape, dtype=bool).ravel()
        else:
            def residual(u: FloatArray) -> tuple[FloatArray, FloatArray]:
                value, slope = self._stiffness_of_u(u)
                return value - s, slope

            # Start from the closed form of equal springs with the mean parameters.
            a_mean = 0.5 * (self.spring1.a + self.spring2.a)
            guess = np.arccosh(np.maximum(s / s_min, 1.0)) / a_mean
            u, converged = solve_increasing(residual, np.zeros(x.shape), u_max, start=guess)
            d2, _ = self._spring2_deflection(u)
        q1 = x + u
        q2 = x - d2
        s_achieved = self.spring1.stiffness(-u) + self.spring2.stiffness(d2)
        clamped = position_clamped | stiffness_clamped
        success = bool(np.all(converged))
        n_clamped = int(np.count_nonzero(clamped))
        message = ('converged' if success else 'some solves did not converge') + \
            (f'; {n_clamped} of {clamped.size} requests clamped' if n_clamped else '')
        return InverseResult(
            q1=_out(q1.reshape(shape)), q2=_out(q2.reshape(shape)),
            position=_out(x.reshape(shape)), stiffness=_out(s_achieved.reshape(shape)),
            position_clamped=_out(position_clamped.reshape(shape)),
            stiffness_clamped=_out(stiffness_clamped.reshape(shape)),
            clamped=_out(clamped.reshape(shape)), success=success, message=message)
