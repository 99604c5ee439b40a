"""
Motor-reference training patterns for learning a qbmove's inverse model (article Fig. 3).

method.md describes five patterns of motor references (q1, q2). Writing the motor mean as
m = (q1 + q2) / 2 (the unloaded shaft position of eq. 4 for equal springs) and the difference as
d = q1 - q2 (twice the preset, qbmove-protocol.md §3.4), this module interprets them as:

- Pattern 1: five sub-patterns with constant difference d = 0, 20, 40, 60, 70 deg; in each, m goes
  from -90 to 90 deg in 5 deg steps (37 steps), so q1 = m + d / 2 and q2 = m - d / 2. Every other
  sub-pattern runs back from 90 to -90 deg (``alternate=True``) so the motors never jump 180 deg
  between sub-patterns; set ``alternate=False`` for the literal -90 -> 90 sweep each time.
- Patterns 2-5: m goes from -90 to 90 deg in the same steps while d follows a triangle wave between
  -60 and 60 deg with n = 1, 2, 3, 4 cycles (pattern 2 has one cycle, pattern 5 four). A cycle
  starts at d = 0, rises to 60, falls to -60 and returns to 0, so each pattern starts and ends at
  zero co-contraction. A negative d co-contracts the springs as much as a positive one (eq. 5 is
  even in the preset) but loads each spring on the other side of its curve.

Every reference is held for a step duration so the board settles (quasi-static samples), or, on
hardware whose settling time is not known beforehand, until :class:`RestPacer` sees every joint
at rest for long enough. The
largest |q| is 125 deg (pattern 1, d = 70), inside the activation limit of 142.8 deg and the
software limits of 164.8 deg (qbmove-protocol.md §3.2, §2); custom settings that leave the limits
are refused.

"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
import numpy.typing as npt

from vsa_ros.core.joint_learner import GateConfig, QuasiStaticGate
from vsa_ros.core.qbmove_model import ACTIVATION_LIMIT

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Constant motor differences of pattern 1 [deg].
PATTERN1_DIFFERENCES_DEG = (0.0, 20.0, 40.0, 60.0, 70.0)
#: Triangle-wave cycles of the difference in patterns 2, 3, 4, 5.
PATTERN_CYCLES = {2: 1, 3: 2, 4: 3, 5: 4}
PATTERN_NUMBERS = (1, 2, 3, 4, 5)


def _mean_sweep(mean_range_deg: tuple[float, float], step_deg: float) -> FloatArray:
    low, high = mean_range_deg
    n_steps = int(round((high - low) / step_deg))
    if n_steps < 1 or not math.isclose(low + n_steps * step_deg, high, abs_tol=1e-9):
        raise ValueError(f'step_deg={step_deg} must divide mean_range_deg={mean_range_deg}')
    return np.linspace(low, high, n_steps + 1)


def _triangle(phase: FloatArray) -> FloatArray:
    # Unit triangle wave: 0 -> 1 -> -1 -> 0 over one period of phase.
    t = np.mod(phase, 1.0)
    return np.where(t < 0.25, 4.0 * t, np.where(t < 0.75, 2.0 - 4.0 * t, 4.0 * t - 4.0))


def training_pattern(number: int, step_deg: float = 5.0,
                     mean_range_deg: tuple[float, float] = (-90.0, 90.0),
                     max_difference_deg: float = 60.0, alternate: bool = True,
                     motor_limit: float = ACTIVATION_LIMIT) -> FloatArray:
    """
    Return one training pattern as motor references.

    Parameters
    ----------
    number : int
        Pattern number, 1 to 5 (article Fig. 3).
    step_deg : float
        Step of the motor mean [deg].
    mean_range_deg : tuple of float
        (start, end) of the motor mean sweep [deg].
    max_difference_deg : float
        Amplitude of the difference triangle wave of patterns 2-5 [deg].
    alternate : bool
        Pattern 1 only: run every other constant-difference sweep backwards.
    motor_limit : float
        Largest |q| allowed [rad]; the activation limit by default.

    Returns
    -------
    ndarray, shape (n_steps, 2)
        Columns q1, q2 [rad].

    """
    if isinstance(number, bool) or not isinstance(number, (int, np.integer)):
        raise TypeError(f'number must be an int, got {type(number).__name__}')
    if number not in PATTERN_NUMBERS:
        raise ValueError(f'number must be one of {PATTERN_NUMBERS}, got {number}')
    if not (math.isfinite(step_deg) and step_deg > 0.0):
        raise ValueError(f'step_deg must be finite and > 0, got {step_deg!r}')
    if not (math.isfinite(max_difference_deg) and max_difference_deg >= 0.0):
        raise ValueError(f'max_difference_deg must be finite and >= 0, got '
                         f'{max_difference_deg!r}')
    mean = _mean_sweep(mean_range_deg, step_deg)
    if number == 1:
        means, differences = [], []
        for i, difference in enumerate(PATTERN1_DIFFERENCES_DEG):
            means.append(mean[::-1] if alternate and i % 2 else mean)
            differences.append(np.full(mean.shape, difference))
        mean_deg = np.concatenate(means)
        difference_deg = np.concatenate(differences)
    else:
        progress = np.linspace(0.0, 1.0, mean.size)
        mean_deg = mean
        difference_deg = max_difference_deg * _triangle(PATTERN_CYCLES[number] * progress)
    q1 = np.radians(mean_deg + 0.5 * difference_deg)
    q2 = np.radians(mean_deg - 0.5 * difference_deg)
    references = np.column_stack([q1, q2])
    peak = float(np.max(np.abs(references)))
    if peak > motor_limit + 1e-12:
        raise ValueError(f'pattern {number} reaches |q| = {peak:.3f} rad, beyond motor_limit = '
                         f'{motor_limit:.3f} rad; reduce mean_range_deg or max_difference_deg')
    return references


@dataclass(frozen=True)
class TrainingSequence:
    """
    A timed sequence of motor references, each held for ``step_duration``.

    Attributes
    ----------
    times : ndarray, shape (n,)
        Start time of each step [s].
    q1, q2 : ndarray, shape (n,)
        Motor references [rad].
    pattern : ndarray of int, shape (n,)
        Pattern number (1-5) of each step.
    step_duration : float
        Hold time of each step [s].
    settle_time : float
        Time after a step's start from which the board is taken as settled [s].

    """

    times: FloatArray
    q1: FloatArray
    q2: FloatArray
    pattern: IntArray
    step_duration: float
    settle_time: float

    def __len__(self) -> int:
        return int(self.times.size)

    @property
    def end_time(self) -> float:
        """Time when the last step ends [s]."""
        return float(self.times[-1] + self.step_duration) if len(self) else 0.0

    @property
    def sample_times(self) -> FloatArray:
        """Return the end of each step, where a quasi-static sample is best taken [s]."""
        return self.times + self.step_duration

    def _index(self, t: npt.ArrayLike) -> IntArray:
        t = np.asarray(t, dtype=np.float64)
        if not np.all(np.isfinite(t)):
            raise ValueError('t must be finite')
        return np.clip(np.searchsorted(self.times, t, side='right') - 1, 0, len(self) - 1)

    def reference_at(self, t: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """
        Return the motor references (q1, q2) held at time t (zero-order hold) [rad].

        Before the first step the first reference is returned, after the end the last.

        Parameters
        ----------
        t : array_like, any shape
            Time [s], on the sequence's clock.

        """
        index = self._index(t)
        return self.q1[index], self.q2[index]

    def settled(self, t: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """
        Return whether t is at least ``settle_time`` into its step (and before the end).

        Parameters
        ----------
        t : array_like, any shape
            Time [s], on the sequence's clock.

        """
        t = np.asarray(t, dtype=np.float64)
        index = self._index(t)
        inside = (t >= self.times[0]) & (t < self.end_time)
        return inside & (t - self.times[index] >= self.settle_time)


def training_sequence(step_duration: float = 0.5, patterns: Sequence[int] = PATTERN_NUMBERS,
                      start_time: float = 0.0, repeats: int = 1,
                      settle_fraction: float = 0.6, **pattern_options: object) -> TrainingSequence:
    """
    Return the training patterns concatenated, with the start time of every step.

    Parameters
    ----------
    step_duration : float
        Hold time of each reference [s], > 0.
    patterns : sequence of int
        Pattern numbers to play, in order.
    start_time : float
        Time of the first step [s].
    repeats : int
        Number of passes over ``patterns`` (incremental relearning uses several).
    settle_fraction : float
        Fraction of a step after which the board is taken as settled, in [0, 1).
    **pattern_options
        Passed to :func:`training_pattern` (step_deg, mean_range_deg, ...).

    Returns
    -------
    TrainingSequence

    """
    if not (math.isfinite(step_duration) and step_duration > 0.0):
        raise ValueError(f'step_duration must be finite and > 0, got {step_duration!r}')
    if not math.isfinite(start_time):
        raise ValueError(f'start_time must be finite, got {start_time!r}')
    if isinstance(repeats, bool) or not isinstance(repeats, (int, np.integer)) or repeats < 1:
        raise ValueError(f'repeats must be an int >= 1, got {repeats!r}')
    if not (0.0 <= settle_fraction < 1.0):
        raise ValueError(f'settle_fraction must be in [0, 1), got {settle_fraction!r}')
    patterns = list(patterns)
    if not patterns:
        raise ValueError('patterns must not be empty')
    blocks = []
    numbers = []
    for _ in range(repeats):
        for number in patterns:
            block = training_pattern(number, **pattern_options)  # type: ignore[arg-type]
            blocks.append(block)
            numbers.append(np.full(len(block), number, dtype=np.int64))
    references = np.concatenate(blocks)
    times = start_time + step_duration * np.arange(len(references), dtype=np.float64)
    return TrainingSequence(times=times, q1=references[:, 0].copy(), q2=references[:, 1].copy(),
                            pattern=np.concatenate(numbers), step_duration=float(step_duration),
                            settle_time=float(settle_fraction * step_duration))


class RestPacer:
    """
    Hold each training step until every joint has rested long enough, or a time limit passed.

    A fixed hold suits one bare actuator, whose shaft settles in a few tenths of a second. On an
    arm, each joint carries its link's inertia on a lightly damped spring (the simulated arm:
    0.01 kg*m^2, 0.05 N*m*s/rad, a ring-down time constant 2 J / b = 0.4 s), so a 10 deg step
    rings for about a second, and a fixed 0.45 s hold gave the quasi-static gate no sample in a
    whole training run. The pacer watches the measured states with the learner's own gate
    (`QuasiStaticGate`, the same thresholds) and ends the step once each joint has been
    quasi-static for ``rest_duration``, so every step yields rest samples and no time is
    wasted on steps that settle early.

    Parameters
    ----------
    n_joints : int
        Number of joints, >= 1.
    gate : GateConfig, optional
        The gate's thresholds (the controller's, so that rest means what the learner accepts).
    rest_duration : float
        Time each joint must have been quasi-static in the step [s], >= 0.
    min_hold : float
        Shortest hold of a step [s], >= 0 (covers the latency before the motion shows).
    max_hold : float
        Longest hold [s], > min_hold: a joint that never rests (e.g. creeping in stiction)
        does not stall training.

    """

    def __init__(self, n_joints: int, gate: GateConfig | None = None,
                 rest_duration: float = 0.2, min_hold: float = 0.25,
                 max_hold: float = 3.0) -> None:
        if isinstance(n_joints, bool) or not isinstance(n_joints, (int, np.integer)) or \
                n_joints < 1:
            raise ValueError(f'n_joints must be an int >= 1, got {n_joints!r}')
        for name, value in (('rest_duration', rest_duration), ('min_hold', min_hold)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
        if not (math.isfinite(max_hold) and max_hold > min_hold):
            raise ValueError(f'max_hold must be finite and > min_hold ({min_hold}), got '
                             f'{max_hold!r}')
        self.gates = [QuasiStaticGate(gate) for _ in range(int(n_joints))]
        self.rest_duration = float(rest_duration)
        self.min_hold = float(min_hold)
        self.max_hold = float(max_hold)
        self._start: float | None = None
        self._rest_since: list[float | None] = [None] * int(n_joints)
        self._last_t = -math.inf
        #: Steps ended by rest and by the time limit.
        self.rested_steps = 0
        self.timed_out_steps = 0

    def start_step(self) -> None:
        """Begin a new step: its hold is timed from the next sample on."""
        self._start = None
        self._rest_since = [None] * len(self.gates)
        for gate in self.gates:
            # The motion the new reference causes must be seen before rest counts again.
            gate.reset()

    def update(self, t: float, shafts: npt.ArrayLike, motors1: npt.ArrayLike,
               motors2: npt.ArrayLike) -> bool:
        """
        Add one measured sample of every joint; return whether the step may end.

        Parameters
        ----------
        t : float
            Sample time [s].
        shafts, motors1, motors2 : array_like, shape (n_joints,)
            Measured shaft and motor positions [rad] (NaN for a joint not measured: it does
            not count as resting).

        """
        shafts, motors1, motors2 = (np.asarray(v, dtype=np.float64).reshape(-1)
                                    for v in (shafts, motors1, motors2))
        n = len(self.gates)
        if not shafts.size == motors1.size == motors2.size == n:
            raise ValueError(f'shafts, motors1, motors2 must have {n} values each')
        t = float(t)
        if not math.isfinite(t):
            return False
        if self._start is None:
            self._start = t
        for i, gate in enumerate(self.gates):
            if gate.update(t, shafts[i], motors1[i], motors2[i]):
                if self._rest_since[i] is None:
                    self._rest_since[i] = t
            else:
                self._rest_since[i] = None
        self._last_t = t
        return self.done()

    def done(self) -> bool:
        """Return whether the current step may end (rested, or held for max_hold)."""
        if self._start is None:
            return False
        held = self._last_t - self._start
        if held < self.min_hold:
            return False
        rested = all(since is not None and self._last_t - since >= self.rest_duration - 1e-6
                     for since in self._rest_since)
        return rested or held >= self.max_hold

    def end_step(self) -> bool:
        """Count the step that ends now; return whether it ended at rest."""
        rested = self._start is not None and all(
            since is not None and self._last_t - since >= self.rest_duration - 1e-6
            for since in self._rest_since)
        if rested:
            self.rested_steps += 1
        else:
            self.timed_out_steps += 1
        return rested
