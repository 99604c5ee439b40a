"""
Joint names of a qbmove board in ``sensor_msgs/JointState``: this package's and qbrobotics'.

A board has two motors and one output shaft. This package names them ``<board>_motor1``,
``<board>_motor2`` and ``<board>_shaft`` (scheme ``'vsa_ros'``); qbrobotics' own ROS driver
(qb_move_hardware_interface) names them ``<board>_motor_1_joint``, ``<board>_motor_2_joint`` and
``<board>_shaft_joint`` and adds ``<board>_stiffness_preset_virtual_joint`` (scheme
``'qbrobotics'``). The virtual joint is not a measurement: reading, it is ignored; in a
JointTrajectory it carries the board's stiffness preset (lwpr_controller).

Every mapping between a board and its joint names goes through this module, so the driver's
output, the controller's input and ``vsa_relearn`` agree on both schemes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

#: Naming schemes: suffixes of motor 1, motor 2, shaft, and the stiffness-preset joint (or '').
_SUFFIXES = {
    'vsa_ros': ('_motor1', '_motor2', '_shaft', ''),
    'qbrobotics': ('_motor_1_joint', '_motor_2_joint', '_shaft_joint',
                   '_stiffness_preset_virtual_joint'),
}
SCHEMES = tuple(_SUFFIXES)
DEFAULT_SCHEME = 'vsa_ros'


@dataclass(frozen=True)
class BoardJoints:
    """
    The joint names of one board in one scheme.

    Attributes
    ----------
    board : str
        Board name (``qbmove1``).
    scheme : str
        ``'vsa_ros'`` or ``'qbrobotics'``.
    motor1, motor2, shaft : str
        Joint names of motor 1, motor 2 and the shaft.
    preset : str
        Name of the stiffness-preset virtual joint; '' where the scheme has none.

    """

    board: str
    scheme: str
    motor1: str
    motor2: str
    shaft: str
    preset: str

    @property
    def measured(self) -> tuple[str, str, str]:
        """Names of what the board measures: motor 1, motor 2, shaft."""
        return self.motor1, self.motor2, self.shaft

    @property
    def motors(self) -> tuple[str, str]:
        """Names of motor 1 and motor 2."""
        return self.motor1, self.motor2


def check_scheme(scheme: str) -> str:
    """
    Return ``scheme`` if it is a known naming scheme.

    Raises
    ------
    ValueError
        Naming the accepted schemes.

    """
    if scheme not in _SUFFIXES:
        raise ValueError(f'joint_naming must be one of {list(SCHEMES)}, got {scheme!r}')
    return scheme


def board_joints(board: str, scheme: str = DEFAULT_SCHEME) -> BoardJoints:
    """
    Return the joint names of a board in a scheme.

    Parameters
    ----------
    board : str
        Board name.
    scheme : str
        ``'vsa_ros'`` or ``'qbrobotics'``.

    """
    motor1, motor2, shaft, preset = _SUFFIXES[check_scheme(scheme)]
    return BoardJoints(board, scheme, board + motor1, board + motor2, board + shaft,
                       board + preset if preset else '')


def joint_names(boards: Sequence[str], scheme: str = DEFAULT_SCHEME) -> list[str]:
    """
    Return motor 1, motor 2 and shaft names of every board, in order (the driver's output).

    Parameters
    ----------
    boards : sequence of str
        Board names in bus order.
    scheme : str
        Naming scheme.

    """
    return [name for board in boards for name in board_joints(board, scheme).measured]


def find_board(names: Iterable[str], board: str) -> BoardJoints | None:
    """
    Return the joints of ``board`` as named in ``names`` (either scheme), None if absent.

    The scheme whose three measured joints are all in ``names`` wins; this package's first.

    Parameters
    ----------
    names : iterable of str
        Joint names of a message.
    board : str
        Board name.

    """
    present = set(names)
    for scheme in SCHEMES:
        joints = board_joints(board, scheme)
        if all(name in present for name in joints.measured):
            return joints
    return None


def boards_in(names: Iterable[str]) -> list[str]:
    """
    Return the boards whose motor 1, motor 2 and shaft are all in ``names`` (sorted).

    Parameters
    ----------
    names : iterable of str
        Joint names of a message; others (a stiffness-preset joint, an arm's other joints) are
        ignored.

    """
    present = set(names)
    found = set()
    for scheme in SCHEMES:
        shaft = _SUFFIXES[scheme][2]
        for name in present:
            if name.endswith(shaft) and len(name) > len(shaft):
                board = name[:-len(shaft)]
                if find_board(present, board) is not None:
                    found.add(board)
    return sorted(found)


def motor_index(boards: Sequence[str]) -> dict[str, tuple[int, int]]:
    """
    Return ``{motor joint name: (board index, motor index 0|1)}`` in every scheme.

    A driver accepts motor commands named in either scheme, whatever it publishes.

    Parameters
    ----------
    boards : sequence of str
        Board names in bus order.

    """
    return {name: (index, motor) for index, board in enumerate(boards)
            for scheme in SCHEMES
            for motor, name in enumerate(board_joints(board, scheme).motors)}
