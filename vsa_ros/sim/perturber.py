"""
The perturbing robot and its F/T sensor (method.md, "Verification by perturbation").

The article verifies the achieved Cartesian stiffness by having a second robot (a Franka Panda with
an Axia80 F/T sensor) push the end effector (EE) of the VSA arm in random XY directions, at most
1.5 cm each way around the equilibrium, and fitting eq. 18 to the measured forces and
displacements. This module simulates that robot:

- `RandomPerturbation`: the perturber's position target. Random waypoints drawn uniformly in the
  square ``centre +- amplitude`` (both axes, so both directions are excited); the target moves
  between consecutive waypoints on a minimum-jerk (quintic) profile of ``move_duration`` seconds
  and then dwells ``dwell_duration`` seconds. A quintic segment stays on the straight line between
  its waypoints, so the target never leaves the square. Peak speed is 1.875 * distance /
  move_duration: with the defaults (1.5 cm, 0.6 s) at most 1.875 * 4.24 cm / 0.6 s = 0.13 m/s, and
  start and end of each move have zero velocity and acceleration, so the arm stays quasi-static
  (its joints settle in a few milliseconds; see vsa_ros/sim/arm.py).
- `ContactModel`: the perturber is a stiff position-controlled robot; its contact with the EE is a
  spring-damper from the moving target to the EE, so the force the arm feels, and hence the EE
  displacement, comes from the arm's own (simulated, true) spring states.
- `ForceTorqueSensor`: measures the contact wrench with Gaussian noise and a constant bias
  (Axia80-like defaults: 0.05 N and 0.002 N*m standard deviation).
- `Perturber`: the three together; ``sample(t, ee_position, ee_velocity)`` returns a
  `PerturbationSample` (time, EE pose, true and measured wrench).

Sign and frame convention (the one of vsa_ros.core.estimation): forces are those applied *to* the
EE by the perturber, in the arm's base frame. A real sensor on the perturber's flange reports the
opposite (the EE's reaction on the tool) in the sensor frame; the simulated sensor reports the
applied force directly so its readings feed the estimator unchanged.

Time is always an argument, never read from a clock, so runs are reproducible from the seed.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np
import numpy.typing as npt

from vsa_ros.core.validators import finite_array, positive

__all__ = [
    'ContactModel',
    'ForceTorqueSensor',
    'PerturbationSample',
    'Perturber',
    'RandomPerturbation',
    'minimum_jerk',
]

FloatArray = npt.NDArray[np.float64]

#: The article's largest perturbation each way around the equilibrium [m].
ARTICLE_AMPLITUDE = 0.015


def minimum_jerk(s: float) -> tuple[float, float]:
    """
    Return the minimum-jerk blend and its derivative at normalised time s.

    Parameters
    ----------
    s : float
        Normalised time in [0, 1] (clipped).

    Returns
    -------
    blend : float
        10 s^3 - 15 s^4 + 6 s^5, from 0 to 1.
    rate : float
        d blend / d s = 30 s^2 (1 - s)^2, zero at both ends.

    """
    s = min(max(s, 0.0), 1.0)
    blend = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    rate = 30.0 * s * s * (1.0 - s) * (1.0 - s)
    return blend, rate


class RandomPerturbation:
    """
    Random quasi-static XY motion around a centre (the perturbing robot's target).

    Waypoint 0 is the centre itself; waypoints 1, 2, ... are uniform in the square
    ``centre +- amplitude``. Segment i moves from waypoint i to i + 1 with a minimum-jerk profile
    in ``move_duration`` seconds, then holds waypoint i + 1 for ``dwell_duration`` seconds.

    Parameters
    ----------
    centre : array_like, shape (2,)
        Centre of the motion (the EE equilibrium) [m].
    amplitude : float
        Largest excursion each way along X and Y [m], in (0, 0.015] by default bound
        ``max_amplitude`` (the article's 1.5 cm).
    move_duration : float
        Duration of one move between waypoints [s].
    dwell_duration : float
        Hold time at each waypoint [s], >= 0.
    seed : int or None
        Seed of the waypoint generator.
    max_amplitude : float
        Upper bound accepted for ``amplitude`` [m].

    """

    def __init__(self, centre: npt.ArrayLike, amplitude: float = ARTICLE_AMPLITUDE,
                 move_duration: float = 0.6, dwell_duration: float = 0.2,
                 seed: int | None = None, max_amplitude: float = ARTICLE_AMPLITUDE) -> None:
        self.centre = finite_array(centre, 'centre', (2,))
        self.amplitude = positive(amplitude, 'amplitude')
        if self.amplitude > max_amplitude:
            raise ValueError(f'amplitude must be <= {max_amplitude} m (the article perturbs at '
                             f'most 1.5 cm each way), got {amplitude!r}')
        self.move_duration = positive(move_duration, 'move_duration')
        self.dwell_duration = positive(dwell_duration, 'dwell_duration', allow_zero=True)
        self._rng = np.random.default_rng(seed)
        self._waypoints: list[FloatArray] = [self.centre.copy()]

    @property
    def period(self) -> float:
        """Duration of one move plus one dwell [s]."""
        return self.move_duration + self.dwell_duration

    @property
    def max_speed(self) -> float:
        """Upper bound of the target speed [m/s]: 1.875 * (diagonal of the square) / move."""
        return 1.875 * 2.0 * math.sqrt(2.0) * self.amplitude / self.move_duration

    def waypoint(self, index: int) -> FloatArray:
        """
        Return waypoint ``index`` (0 is the centre), generating waypoints as needed.

        Parameters
        ----------
        index : int
            Waypoint number, >= 0.

        Returns
        -------
        ndarray, shape (2,)
            Position [m].

        """
        if index < 0:
            raise ValueError(f'index must be >= 0, got {index}')
        while len(self._waypoints) <= index:
            offset = self._rng.uniform(-self.amplitude, self.amplitude, size=2)
            self._waypoints.append(self.centre + offset)
        return self._waypoints[index].copy()

    def target(self, t: float) -> tuple[FloatArray, FloatArray]:
        """
        Return the target position and velocity at time t since the start.

        Parameters
        ----------
        t : float
            Time since the start of the perturbation [s]; before 0 the target is the centre.

        Returns
        -------
        position : ndarray, shape (2,)
            Target position [m].
        velocity : ndarray, shape (2,)
            Target velocity [m/s].

        """
        if not math.isfinite(t):
            raise ValueError(f't must be finite, got {t!r}')
        if t <= 0.0:
            return self.centre.copy(), np.zeros(2)
        segment = int(t // self.period)
        local = t - segment * self.period
        start = self.waypoint(segment)
        end = self.waypoint(segment + 1)
        blend, rate = minimum_jerk(local / self.move_duration)
        position = start + blend * (end - start)
        if local >= self.move_duration:
            return end, np.zeros(2)
        return position, (rate / self.move_duration) * (end - start)


@dataclass(frozen=True)
class ContactModel:
    """
    Spring-damper contact between the perturber's target and the EE.

    The perturber is a stiff position-controlled robot: the force it applies to the EE is
    ``stiffness * (target - ee) + damping * (target_velocity - ee_velocity)``. The contact
    stiffness must be much larger than the arm's Cartesian stiffness so the EE follows the target
    (the EE then deviates from the target by F / stiffness, about 0.4 mm for 4 N at 1e4 N/m).
    The defaults keep the coupled step of vsa_ros/sim/arm.py stable at 1 kHz (see there).

    Attributes
    ----------
    stiffness : float
        Contact stiffness [N/m].
    damping : float
        Contact damping [N*s/m].

    """

    stiffness: float = 1.0e4
    damping: float = 10.0

    def __post_init__(self) -> None:
        positive(self.stiffness, 'stiffness')
        positive(self.damping, 'damping', allow_zero=True)

    def force(self, target: FloatArray, target_velocity: FloatArray, ee_position: FloatArray,
              ee_velocity: FloatArray) -> FloatArray:
        """
        Return the force the perturber applies to the EE [N], shape (2,).

        Parameters
        ----------
        target, target_velocity : ndarray, shape (2,)
            Perturber target position [m] and velocity [m/s].
        ee_position, ee_velocity : ndarray, shape (2,)
            EE position [m] and velocity [m/s].

        """
        return (self.stiffness * (np.asarray(target) - ee_position)
                + self.damping * (np.asarray(target_velocity) - ee_velocity))


class ForceTorqueSensor:
    """
    Six-axis F/T sensor with white Gaussian noise and a constant bias.

    Defaults resemble an ATI Axia80 (force noise about 0.05 N, torque noise about 0.002 N*m
    standard deviation per axis). The bias is drawn once from N(0, bias_std^2) per axis unless
    given; a real sensor's bias comes from mounting and temperature drift and is not removed by
    taring during contact.

    Parameters
    ----------
    force_noise_std : float
        Standard deviation of each force axis's noise [N].
    torque_noise_std : float
        Standard deviation of each torque axis's noise [N*m].
    force_bias : array_like, shape (3,), optional
        Constant force bias [N]; drawn from ``bias_std`` when None.
    torque_bias : array_like, shape (3,), optional
        Constant torque bias [N*m]; drawn from ``bias_std`` / 10 m when None.
    bias_std : float
        Standard deviation of a drawn force bias [N].
    seed : int or None
        Seed of the noise and bias generator.

    """

    def __init__(self, force_noise_std: float = 0.05, torque_noise_std: float = 0.002,
                 force_bias: npt.ArrayLike | None = None,
                 torque_bias: npt.ArrayLike | None = None, bias_std: float = 0.3,
                 seed: int | None = None) -> None:
        self.force_noise_std = positive(force_noise_std, 'force_noise_std', allow_zero=True)
        self.torque_noise_std = positive(torque_noise_std, 'torque_noise_std', allow_zero=True)
        bias_std = positive(bias_std, 'bias_std', allow_zero=True)
        self._rng = np.random.default_rng(seed)
        self.force_bias = self._bias(force_bias, bias_std, 'force_bias')
        self.torque_bias = self._bias(torque_bias, bias_std * 0.1, 'torque_bias')

    def _bias(self, value: npt.ArrayLike | None, std: float, name: str) -> FloatArray:
        if value is None:
            return self._rng.normal(0.0, std, size=3) if std > 0.0 else np.zeros(3)
        bias = np.asarray(value, dtype=float)
        if bias.shape != (3,) or not np.all(np.isfinite(bias)):
            raise ValueError(f'{name} must be a finite 3-vector, got {value!r}')
        return bias.copy()

    def measure(self, force: npt.ArrayLike, torque: npt.ArrayLike = (0.0, 0.0, 0.0)
                ) -> tuple[FloatArray, FloatArray]:
        """
        Return one noisy, biased reading of a true wrench.

        Parameters
        ----------
        force : array_like, shape (3,) or (2,)
            True force [N] (a planar force gets z = 0).
        torque : array_like, shape (3,)
            True torque [N*m].

        Returns
        -------
        force : ndarray, shape (3,)
            Measured force [N].
        torque : ndarray, shape (3,)
            Measured torque [N*m].

        """
        f = np.zeros(3)
        f_in = np.asarray(force, dtype=float)
        if f_in.shape not in ((2,), (3,)):
            raise ValueError(f'force must have shape (2,) or (3,), got {f_in.shape}')
        f[:f_in.shape[0]] = f_in
        m = np.asarray(torque, dtype=float)
        if m.shape != (3,):
            raise ValueError(f'torque must have shape (3,), got {m.shape}')
        noise_f = self._rng.normal(0.0, self.force_noise_std, size=3)
        noise_m = self._rng.normal(0.0, self.torque_noise_std, size=3)
        return f + self.force_bias + noise_f, m + self.torque_bias + noise_m


@dataclass(frozen=True)
class PerturbationSample:
    """
    One sample of the perturbation experiment.

    Attributes
    ----------
    time : float
        Time since the start of the perturbation [s].
    ee_position : ndarray, shape (2,)
        EE position in the arm's base frame [m].
    ee_orientation : float
        EE orientation about Z [rad] (eq. 9).
    target : ndarray, shape (2,)
        Perturber target position [m].
    force : ndarray, shape (2,)
        True force applied to the EE [N].
    measured_force : ndarray, shape (3,)
        F/T reading of the force [N] (noise and bias included).
    measured_torque : ndarray, shape (3,)
        F/T reading of the torque [N*m].

    """

    time: float
    ee_position: FloatArray
    ee_orientation: float
    target: FloatArray
    force: FloatArray
    measured_force: FloatArray
    measured_torque: FloatArray


class Perturber:
    """
    The perturbing robot: a moving target, a spring-damper contact and an F/T sensor.

    Parameters
    ----------
    motion : RandomPerturbation
        Target motion.
    contact : ContactModel, optional
        Contact between target and EE.
    sensor : ForceTorqueSensor, optional
        F/T sensor measuring the contact wrench.

    """

    def __init__(self, motion: RandomPerturbation, contact: ContactModel | None = None,
                 sensor: ForceTorqueSensor | None = None) -> None:
        self.motion = motion
        self.contact = contact if contact is not None else ContactModel()
        self.sensor = sensor if sensor is not None else ForceTorqueSensor()

    def contact_force(self, t: float, ee_position: FloatArray,
                      ee_velocity: FloatArray) -> FloatArray:
        """
        Return the true force applied to the EE at time t [N], shape (2,).

        Parameters
        ----------
        t : float
            Time since the start of the perturbation [s].
        ee_position, ee_velocity : ndarray, shape (2,)
            EE position [m] and velocity [m/s].

        """
        target, target_velocity = self.motion.target(t)
        return self.contact.force(target, target_velocity, ee_position, ee_velocity)

    def sample(self, t: float, ee_position: FloatArray, ee_orientation: float,
               force: FloatArray) -> PerturbationSample:
        """
        Measure the contact with the F/T sensor and return a `PerturbationSample`.

        Parameters
        ----------
        t : float
            Time since the start of the perturbation [s].
        ee_position : ndarray, shape (2,)
            EE position [m].
        ee_orientation : float
            EE orientation [rad].
        force : ndarray, shape (2,)
            True contact force on the EE [N] (as computed by the arm's coupled step).

        """
        target, _ = self.motion.target(t)
        measured_force, measured_torque = self.sensor.measure(force)
        return PerturbationSample(time=float(t), ee_position=np.array(ee_position, dtype=float),
                                  ee_orientation=float(ee_orientation), target=target,
                                  force=np.array(force, dtype=float),
                                  measured_force=measured_force, measured_torque=measured_torque)
