"""
Physics of one qbmove: two position-servoed motors, two non-linear springs, one output shaft.

Pure numpy (no serial port, no clock): others can step it directly, e.g. to couple a shaft to an
arm link.  SI units throughout (rad, rad/s, N·m, A, s), in the board's *internal* frame (the
frame of the firmware's internal encoder ticks; the FW-ADV sign quirk is applied by the board,
not here).

Model (qbmove-protocol.md §7, method.md eq. 4-5)

- Spring i joins motor i (angle q_i) and the shaft (angle x).  Its restoring torque on the
  shaft is ``tau_i = -k_i sinh(a_i (x - q_i))`` (method.md after eq. 5; core's
  ``SpringParameters``, whose defaults are the nominal springs); motor i feels ``-tau_i``.
  Asymmetry by giving each spring its own (k_i, a_i), wear by changing them at run time
  (``set_spring``).
- True joint stiffness ``S = sum_i a_i k_i cosh(a_i (x - q_i))`` (eq. 5), equilibrium of
  symmetric springs at ``x = (q1 + q2) / 2`` (eq. 4).
- Shaft: ``J x'' = -(tau_1 + tau_2) - b x' - f_c sign(x') + tau_ext`` with stiction: the shaft
  sticks while it is (nearly) at rest and the other torques are within ``f_c``.  Integrated
  semi-implicitly with sub-steps sized to the current stiffness (``omega h <= 0.2``) while that
  needs sub-steps of at least ``stiff_substep``; stiffer than that (high co-contraction, where
  cosh makes S grow by orders of magnitude and the explicit cost with it), each sub-step solves
  the shaft exactly for the springs linearised about their equilibrium (an exponential
  integrator: stable at any stiffness, cost bounded by ``max_substep``).
- Motors: position servos with a first-order approach to their reference and a speed limit,
  arriving (and stopping) once within one internal encoder tick of it; when disabled they hold
  still (the gearbox is not back-drivable [I]).
- Deflection stop: no spring deflects by more than ``max_deflection`` (0.8 rad): the third-party
  "datasheet" model GZ-adv saturates each deflection at +-0.8 rad (qbmove-protocol.md §7,
  ``advanced_plugin.cpp``) [V there; a mechanical stop inferred, I].  A motor driven further
  stalls at the stop (so ``qbadmin -s 20000,-20000``, references +-2.876 rad, leaves the motors
  at +-0.8 rad of the shaft, about 4200 wire ticks, as the real device cannot co-contract to
  +-164 deg either: its calibration stops at 1 A, §3.4), and a load beyond the stop's torque
  puts the shaft against the stop, at rest.  This bounds the spring state where a real qbmove
  bounds it: at most ``k sinh(0.8 a)`` = 2.7 N·m and ``a k cosh(0.8 a)`` = 18 N·m/rad per
  spring (§7: 2.4 N·m with GZ-adv's own k and a).  ``math.inf`` removes the stop.
- Motor currents: ``i_m = c_t tau_i + i_f sign(q_i') + noise``, low-pass filtered as the
  firmware filters them (§3.3); signed by the torque the motor produces in the internal frame.
- Encoders: 65536 internal ticks per turn quantised to 16 ticks (12-bit sensor, §3.1),
  ``encoder_ticks``.

Public API: ``QbmovePhysicsParams``, ``QbmovePhysics`` (``step(dt)``,
``set_motor_references``, ``motors_enabled``, ``external_torque``, ``set_spring``, the true
state properties, ``angles()``, ``currents()``, ``static_equilibrium``), ``encoder_ticks``,
``TICKS_PER_TURN``, ``RAD_PER_INTERNAL_TICK``, ``ENCODER_QUANTUM``.
"""

from __future__ import annotations

import dataclasses
import math
import random

import numpy as np
import numpy.typing as npt
from scipy import optimize

from vsa_ros.core.qbmove_model import DEFAULT_MAX_DEFLECTION, SpringParameters
from vsa_ros.core.validators import positive

__all__ = [
    'ENCODER_QUANTUM', 'QbmovePhysics', 'QbmovePhysicsParams', 'RAD_PER_INTERNAL_TICK',
    'TICKS_PER_TURN', 'encoder_ticks',
]

#: Internal encoder ticks per revolution (§3.1).
TICKS_PER_TURN = 65536
#: Angle of one internal tick [rad].
RAD_PER_INTERNAL_TICK = 2.0 * math.pi / TICKS_PER_TURN
#: Real quantum of the 12-bit sensor in internal ticks (§3.1).
ENCODER_QUANTUM = 16


@dataclasses.dataclass
class QbmovePhysicsParams:
    """
    Parameters of the physical model.

    Attributes
    ----------
    springs : tuple of 2 SpringParameters
        Spring of motor 1 and of motor 2.
    shaft_inertia : float
        J [kg·m²] of the shaft plus whatever is attached to it.
    shaft_damping : float
        b [N·m·s/rad] (GZ-adv uses 0.05, §7).
    shaft_coulomb : float
        Coulomb (and stiction) friction f_c [N·m] of the shaft (GZ-nick: 0.01, §7).
    motor_time_constant : float
        Time constant [s] of the motor servo's approach to its reference.
    motor_max_speed : float
        Speed limit [rad/s] of each motor.
    current_per_torque : float
        c_t [A/(N·m)]: motor current per N·m of spring torque held [I]; 1.5 A/N·m makes the
        calibration threshold (1 A, §3.4) fall near the default max co-contraction.
    friction_current : float
        i_f [A] drawn when a motor moves.
    current_noise : float
        Standard deviation [A] of the current noise.
    current_filter_time : float
        Time constant [s] of the current low-pass filter.
    max_substep : float
        Longest integration sub-step [s].
    stiff_substep : float
        Shortest explicit sub-step [s]: where the stiffness would need shorter ones, the shaft
        is integrated exactly about its linearised equilibrium instead (see the module
        docstring).  The default keeps every preset of §7 (S <= 10 N·m/rad: one sub-step per
        ms) on the explicit scheme and takes over above S ~ 16 000 N·m/rad (reachable only
        without the deflection stop).
    max_deflection : float
        Deflection stop of each spring [rad], |x - q_i| <= max_deflection (module docstring;
        GZ-adv's 0.8 rad, qbmove-protocol.md §7); ``math.inf``: no stop.

    """

    springs: tuple[SpringParameters, SpringParameters] = dataclasses.field(
        default_factory=lambda: (SpringParameters(), SpringParameters()))
    shaft_inertia: float = 1.0e-3
    shaft_damping: float = 0.05
    shaft_coulomb: float = 0.01
    motor_time_constant: float = 0.02
    motor_max_speed: float = 6.0
    current_per_torque: float = 1.5
    friction_current: float = 0.05
    current_noise: float = 0.005
    current_filter_time: float = 0.005
    max_substep: float = 1.0e-3
    stiff_substep: float = 5.0e-5
    max_deflection: float = DEFAULT_MAX_DEFLECTION

    def __post_init__(self) -> None:
        if len(self.springs) != 2:
            raise ValueError(f'springs must hold 2 SpringParameters, got {len(self.springs)}')
        for index, spring in enumerate(self.springs):
            if not isinstance(spring, SpringParameters):
                raise TypeError(f'springs[{index}] must be SpringParameters, got '
                                f'{type(spring).__name__}')
        self.springs = (self.springs[0], self.springs[1])
        for name in ('shaft_inertia', 'motor_time_constant', 'motor_max_speed', 'max_substep',
                     'stiff_substep'):
            positive(getattr(self, name), name)
        for name in ('shaft_damping', 'shaft_coulomb', 'current_per_torque', 'friction_current',
                     'current_noise', 'current_filter_time'):
            positive(getattr(self, name), name, allow_zero=True)
        if not (self.max_deflection > 0):       # also refuses NaN; inf = no stop
            raise ValueError(f'max_deflection must be > 0 [rad] (inf: no stop), '
                             f'got {self.max_deflection}')


def encoder_ticks(angle: float) -> int:
    """
    Return the internal encoder reading of ``angle``: 65536 ticks/turn, 16-tick quantum (§3.1).

    Parameters
    ----------
    angle : float
        Angle [rad] (multi-turn; the firmware counts turns).

    """
    return int(math.floor(angle / RAD_PER_INTERNAL_TICK / ENCODER_QUANTUM)) * ENCODER_QUANTUM


class QbmovePhysics:
    """
    Time-stepped physical state of one qbmove (see the module docstring for the model).

    Parameters
    ----------
    params : QbmovePhysicsParams, optional
        Model parameters (copied).
    motor_positions : array_like, shape (2,)
        Initial motor angles [rad].
    shaft_position : float, optional
        Initial shaft angle [rad]; default: the static equilibrium.
    seed : int or None
        Seed of the current-noise generator (deterministic runs).

    """

    def __init__(self, params: QbmovePhysicsParams | None = None,
                 motor_positions: npt.ArrayLike = (0.0, 0.0),
                 shaft_position: float | None = None, seed: int | None = 0) -> None:
        self.params = dataclasses.replace(params) if params is not None else \
            QbmovePhysicsParams()
        q = np.asarray(motor_positions, dtype=np.float64)
        if q.shape != (2,) or not np.all(np.isfinite(q)):
            raise ValueError(f'motor_positions must be 2 finite angles [rad], got {q}')
        # Python floats in the hot path: a 1 kHz step of 4 boards must stay cheap.
        self._rng = random.Random(seed)
        self.time = 0.0
        self._q = [float(q[0]), float(q[1])]
        self._qd = [0.0, 0.0]
        self._q_ref = [float(q[0]), float(q[1])]
        self.motors_enabled = False
        self.external_torque = 0.0
        self._x = self.static_equilibrium() if shaft_position is None else float(shaft_position)
        self._xd = 0.0
        self._current = [0.0, 0.0]

    # ------------------------------------------------------------------------- inputs

    def set_motor_references(self, q1: float, q2: float) -> None:
        """
        Set the motor servo references [rad].

        Parameters
        ----------
        q1, q2 : float
            References of motor 1 and motor 2 [rad].

        """
        if not (math.isfinite(q1) and math.isfinite(q2)):
            raise ValueError(f'references must be finite, got {q1}, {q2}')
        self._q_ref[0] = float(q1)
        self._q_ref[1] = float(q2)

    def set_spring(self, index: int, k: float | None = None, a: float | None = None) -> None:
        """
        Change one spring's parameters at run time (asymmetry, wear).

        Parameters
        ----------
        index : int
            0 for motor 1's spring, 1 for motor 2's.
        k : float, optional
            New torque scale [N·m].
        a : float, optional
            New shape factor [1/rad].

        """
        if index not in (0, 1):
            raise ValueError(f'index must be 0 or 1, got {index}')
        old = self.params.springs[index]
        new = SpringParameters(k=old.k if k is None else k, a=old.a if a is None else a)
        springs = list(self.params.springs)
        springs[index] = new
        self.params.springs = (springs[0], springs[1])

    def set_shaft_state(self, position: float, velocity: float = 0.0) -> None:
        """
        Place the shaft (e.g. when an outer simulation owns the link dynamics).

        Parameters
        ----------
        position : float
            Shaft angle [rad].
        velocity : float
            Shaft speed [rad/s].

        """
        if not (math.isfinite(position) and math.isfinite(velocity)):
            raise ValueError('position and velocity must be finite')
        self._x = float(position)
        self._xd = float(velocity)

    def set_motor_positions(self, q1: float, q2: float) -> None:
        """Place the motors (and their references) at the given angles [rad], at rest."""
        if not (math.isfinite(q1) and math.isfinite(q2)):
            raise ValueError('motor positions must be finite')
        self._q = [float(q1), float(q2)]
        self._q_ref = [float(q1), float(q2)]
        self._qd = [0.0, 0.0]

    # -------------------------------------------------------------------------- state

    def angles(self) -> tuple[float, float, float]:
        """Return (q1, q2, x) [rad] as floats: the cheap accessor for per-cycle readers."""
        return self._q[0], self._q[1], self._x

    def currents(self) -> tuple[float, float]:
        """Return the filtered motor currents [A] as floats (see ``motor_currents``)."""
        return self._current[0], self._current[1]

    @property
    def motor_positions(self) -> npt.NDArray[np.float64]:
        """Return the true motor angles q [rad], shape (2,)."""
        return np.array(self._q)

    @property
    def motor_velocities(self) -> npt.NDArray[np.float64]:
        """Return the true motor speeds [rad/s], shape (2,)."""
        return np.array(self._qd)

    @property
    def motor_references(self) -> npt.NDArray[np.float64]:
        """Return the servo references [rad], shape (2,)."""
        return np.array(self._q_ref)

    @property
    def shaft_position(self) -> float:
        """Return the true shaft angle x [rad]."""
        return self._x

    @property
    def shaft_velocity(self) -> float:
        """Return the true shaft speed [rad/s]."""
        return self._xd

    @property
    def spring_torques(self) -> npt.NDArray[np.float64]:
        """Return each spring's restoring torque on the shaft, -k_i sinh(a_i (x - q_i)) [N·m]."""
        return np.array([spring.scalar_torque(self._x - q)
                         for spring, q in zip(self.params.springs, self._q)])

    @property
    def elastic_torque(self) -> float:
        """Return the torque of both springs on the shaft, tau_1 + tau_2 [N·m]."""
        return float(np.sum(self.spring_torques))

    @property
    def stiffness(self) -> float:
        """Return the true joint stiffness sum_i a_i k_i cosh(a_i (x - q_i)) [N·m/rad] (eq. 5)."""
        return float(sum(spring.scalar_stiffness(self._x - q)
                         for spring, q in zip(self.params.springs, self._q)))

    @property
    def motor_currents(self) -> npt.NDArray[np.float64]:
        """Return the filtered motor currents [A], shape (2,), signed as the motor torque."""
        return np.array(self._current)

    def static_equilibrium(self, external_torque: float | None = None) -> float:
        """
        Return the shaft angle where the springs balance ``external_torque`` at the current q.

        Parameters
        ----------
        external_torque : float, optional
            Load [N·m]; default the current ``external_torque``.

        """
        tau_ext = self.external_torque if external_torque is None else float(external_torque)
        s1, s2 = self.params.springs
        q = list(self._q)

        def residual(x: float) -> float:
            return tau_ext + (s1.scalar_torque(x - q[0]) + s2.scalar_torque(x - q[1]))

        low, high = float(np.min(q)) - 1.0, float(np.max(q)) + 1.0
        while residual(low) < 0:
            low -= 1.0
        while residual(high) > 0:
            high += 1.0
        return float(optimize.brentq(residual, low, high, xtol=1e-12))

    # ---------------------------------------------------------------------- dynamics

    def step(self, dt: float) -> None:
        """
        Advance the model by ``dt`` seconds (sub-stepped internally as needed).

        Parameters
        ----------
        dt : float
            Time step [s], >= 0.

        """
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f'dt must be finite and >= 0, got {dt}')
        if dt == 0:
            return
        p = self.params
        s1, s2 = p.springs
        remaining = dt
        while remaining > 1e-15:
            # Sub-step so that omega * h <= 0.2 at the present stiffness (semi-implicit Euler
            # is stable for omega * h < 2; the margin keeps the oscillation accurate).
            x, q1, q2 = self._x, self._q[0], self._q[1]
            stiff = s1.scalar_stiffness(x - q1) + s2.scalar_stiffness(x - q2)
            h_explicit = 0.2 * math.sqrt(p.shaft_inertia / stiff)
            if h_explicit >= min(remaining, p.stiff_substep):
                h = min(remaining, p.max_substep, h_explicit)
                self._substep(h, s1, s2)
            else:
                h = min(remaining, p.max_substep)
                self._substep(h, s1, s2, stiff=True)
            remaining -= h
        self.time += dt
        self._update_currents(dt)

    def _substep(self, h: float, s1: SpringParameters, s2: SpringParameters,
                 stiff: bool = False) -> None:
        p = self.params
        q1, q2 = float(self._q[0]), float(self._q[1])
        stop = p.max_deflection
        x_old = self._x
        # Motors: first-order servo with a speed limit, never overshooting the reference, and
        # stalled at the deflection stop (a motor already beyond it may only come back).
        if self.motors_enabled:
            vmax_step = p.motor_max_speed * h
            gain = h / p.motor_time_constant
            new = []
            for q, ref in ((q1, self._q_ref[0]), (q2, self._q_ref[1])):
                err = ref - q
                if abs(err) <= RAD_PER_INTERNAL_TICK:
                    # Within one tick of the firmware's position the PID sees no error: the
                    # motor has arrived and stops (an exponential approach would creep on at
                    # nano-radians per second, drawing full Coulomb friction current for
                    # ~0.3 s after every step, which a stalled real servo does not).
                    move = err
                else:
                    move = max(-vmax_step, min(vmax_step, err * min(gain, 1.0)))
                new.append(min(max(q + move, min(q, x_old - stop)), max(q, x_old + stop)))
            self._qd[0] = (new[0] - q1) / h
            self._qd[1] = (new[1] - q2) / h
            q1, q2 = new
            self._q = new
        else:
            self._qd = [0.0, 0.0]
        if stiff:
            self._stiff_shaft(h, q1, q2, s1, s2)
        else:
            self._explicit_shaft(h, q1, q2, s1, s2)
        # The shaft against a stop comes to rest there (both springs' stops bound it).
        low, high = max(q1, q2) - stop, min(q1, q2) + stop
        if low <= high and not low <= self._x <= high:
            self._x = min(max(self._x, low), high)
            self._xd = 0.0

    def _explicit_shaft(self, h: float, q1: float, q2: float, s1: SpringParameters,
                        s2: SpringParameters) -> None:
        p = self.params
        # Shaft: semi-implicit Euler with viscous damping, Coulomb friction and stiction.
        x = self._x
        drive = self.external_torque + s1.scalar_torque(x - q1) + s2.scalar_torque(x - q2)
        v = self._xd
        j = p.shaft_inertia
        damp = 1.0 + p.shaft_damping * h / j
        if v == 0.0:
            if abs(drive) <= p.shaft_coulomb:
                return       # stuck: static friction holds the shaft
            v_new = (drive - math.copysign(p.shaft_coulomb, drive)) * h / j / damp
        else:
            v_new = (v + (drive - math.copysign(p.shaft_coulomb, v)) * h / j) / damp
            if v_new * v < 0:
                # The shaft came to rest within this sub-step; whether it breaks away again
                # is decided at the next one.
                v_new = 0.0
        self._xd = v_new
        self._x = x + v_new * h

    def _stiff_shaft(self, h: float, q1: float, q2: float, s1: SpringParameters,
                     s2: SpringParameters) -> None:
        # Exponential integration of the stiff shaft mode: find the equilibrium x_e of all the
        # torques at the new motor angles (Coulomb friction as the constant torque of the
        # present direction of motion), linearise the springs there (stiffness S), and advance
        # J y'' + b y' + S y = 0, y = x - x_e, exactly over h.  The linear solution never gains
        # energy whatever S h^2 / J is, so the cost no longer grows with cosh.
        p = self.params
        x, v = self._x, self._xd
        tau_ext = self.external_torque
        drive = tau_ext + s1.scalar_torque(x - q1) + s2.scalar_torque(x - q2)
        if v == 0.0:
            if abs(drive) <= p.shaft_coulomb:
                return       # stuck: static friction holds the shaft
            friction = math.copysign(p.shaft_coulomb, drive)
        else:
            friction = math.copysign(p.shaft_coulomb, v)
        # Newton on the strictly decreasing net torque, steps capped at 1/a so sinh cannot
        # overflow from the flat side; from the steep side it converges monotonically.
        cap = 1.0 / max(s1.a, s2.a)
        x_e = x
        for _ in range(100):
            net = tau_ext - friction + s1.scalar_torque(x_e - q1) + s2.scalar_torque(x_e - q2)
            slope = s1.scalar_stiffness(x_e - q1) + s2.scalar_stiffness(x_e - q2)
            dx = max(-cap, min(cap, net / slope))
            x_e += dx
            if abs(dx) <= 1e-15 + 1e-13 * abs(x_e):
                break
        stiff = s1.scalar_stiffness(x_e - q1) + s2.scalar_stiffness(x_e - q2)
        j = p.shaft_inertia
        alpha = 0.5 * p.shaft_damping / j
        w0_sq = stiff / j
        wd_sq = w0_sq - alpha * alpha
        # c = cos(wd h), sn = sin(wd h) / wd, continued to the over- and critically damped cases.
        if wd_sq > 0.0:
            wd = math.sqrt(wd_sq)
            c, sn = math.cos(wd * h), math.sin(wd * h) / wd
        elif wd_sq < 0.0:
            wd = math.sqrt(-wd_sq)
            c, sn = math.cosh(wd * h), math.sinh(wd * h) / wd
        else:
            c, sn = 1.0, h
        decay = math.exp(-alpha * h)
        y = x - x_e
        self._x = x_e + decay * (y * c + (v + alpha * y) * sn)
        self._xd = decay * (v * c - (w0_sq * y + alpha * v) * sn)

    def _update_currents(self, dt: float) -> None:
        p = self.params
        noise = p.current_noise
        gauss = self._rng.gauss
        alpha = dt / (p.current_filter_time + dt) if p.current_filter_time > 0 else 1.0
        if self.motors_enabled:
            x = self._x
            for i, spring in enumerate(p.springs):
                # The motor holds its spring's torque on the shaft: the current is signed by it.
                tau = spring.scalar_torque(x - self._q[i])
                qd = self._qd[i]
                moving = 0.0 if abs(qd) <= 1e-6 else math.copysign(1.0, qd)
                target = p.current_per_torque * tau + p.friction_current * moving
                if noise > 0:
                    target += gauss(0.0, noise)
                self._current[i] += alpha * (target - self._current[i])
        else:
            # No PWM, no current; only the sensor noise remains.
            for i in range(2):
                target = gauss(0.0, noise) if noise > 0 else 0.0
                self._current[i] += alpha * (target - self._current[i])
