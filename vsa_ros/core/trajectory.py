"""
Joint references along a trajectory: linear interpolation between timed points.

``lwpr_controller`` takes ``trajectory_msgs/JointTrajectory`` as tools such as MoveIt or
rqt_joint_trajectory_controller send it: timed points of shaft positions and stiffnesses (or
qbrobotics' stiffness preset, converted with the static model). The controller samples the
trajectory at its command rate; between points the references move linearly, after the last
point they hold it.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from vsa_ros.core.qbmove_model import QbmoveModel

FloatArray = npt.NDArray[np.float64]


def preset_stiffness(model: QbmoveModel, positions: npt.ArrayLike,
                     presets: npt.ArrayLike) -> FloatArray:
    """
    Return the joint stiffness [N*m/rad] of a stiffness preset, as qbrobotics' driver means it.

    The preset is a fraction in [0, 1] of the model's largest co-contraction ``max_preset``; the
    motors sit at ``position +- preset * max_preset`` and the stiffness is eq. 5 there.

    Parameters
    ----------
    model : QbmoveModel
        The static spring model (the controller's prior).
    positions : array_like
        Shaft positions [rad].
    presets : array_like, same shape
        Presets in [0, 1]; NaN gives NaN.

    Raises
    ------
    ValueError
        If a finite preset is outside [0, 1].

    """
    x = np.asarray(positions, dtype=np.float64)
    p = np.asarray(presets, dtype=np.float64)
    given = np.isfinite(p)
    if np.any((p[given] < 0.0) | (p[given] > 1.0)):
        raise ValueError(f'stiffness presets must be in [0, 1], got {p[given].tolist()}')
    u = np.where(given, p, 0.0) * model.max_preset
    stiffness = np.asarray(model.stiffness(x, x + u, x - u), dtype=np.float64)
    return np.where(given & np.isfinite(x), stiffness, np.nan)


class ReferenceTrajectory:
    """
    Position and stiffness references of several joints at timed points.

    Parameters
    ----------
    times : array_like, shape (n_points,)
        Time of each point from the trajectory's start [s], non-decreasing, >= 0.
    positions, stiffnesses : array_like, shape (n_points, n_joints)
        References [rad], [N*m/rad]; a NaN column is a joint the trajectory does not move.

    Raises
    ------
    ValueError
        Shapes differ, no point, times decrease or are negative, or a column mixes NaN and
        finite values.

    """

    def __init__(self, times: npt.ArrayLike, positions: npt.ArrayLike,
                 stiffnesses: npt.ArrayLike) -> None:
        self.times = np.asarray(times, dtype=np.float64)
        self.positions = np.asarray(positions, dtype=np.float64)
        self.stiffnesses = np.asarray(stiffnesses, dtype=np.float64)
        if self.times.ndim != 1 or self.times.size == 0:
            raise ValueError(f'times must be a non-empty 1-D array, got shape '
                             f'{self.times.shape}')
        shape = (self.times.size, self.positions.shape[-1] if self.positions.ndim == 2 else -1)
        if self.positions.shape != shape or self.stiffnesses.shape != shape:
            raise ValueError(f'positions and stiffnesses must have shape (n_points, n_joints) '
                             f'with n_points {self.times.size}, got {self.positions.shape} and '
                             f'{self.stiffnesses.shape}')
        if not np.all(np.isfinite(self.times)) or self.times[0] < 0.0 or \
                np.any(np.diff(self.times) < 0.0):
            raise ValueError(f'times must be finite, >= 0 and non-decreasing, got '
                             f'{self.times.tolist()}')
        for name, values in (('positions', self.positions), ('stiffnesses', self.stiffnesses)):
            finite = np.isfinite(values)
            if np.any(finite.any(axis=0) & ~finite.all(axis=0)):
                raise ValueError(f'{name}: a joint must be given at every point or at none')
        #: Joints the trajectory moves.
        self.moves = np.isfinite(self.positions).all(axis=0)

    @property
    def duration(self) -> float:
        """Time of the last point [s]."""
        return float(self.times[-1])

    def sample(self, elapsed: float) -> tuple[FloatArray, FloatArray]:
        """
        Return (positions, stiffnesses), shape (n_joints,), at ``elapsed`` s from the start.

        Linear between points, the first point before it, the last after it; NaN for joints
        the trajectory does not move.

        Parameters
        ----------
        elapsed : float
            Time since the trajectory's start [s].

        """
        t = float(elapsed)
        positions = np.full(self.positions.shape[1], np.nan)
        stiffnesses = np.full(self.positions.shape[1], np.nan)
        for joint in np.flatnonzero(self.moves):
            positions[joint] = np.interp(t, self.times, self.positions[:, joint])
            stiffnesses[joint] = np.interp(t, self.times, self.stiffnesses[:, joint])
        return positions, stiffnesses
