"""
Message <-> numpy conversions of the vsa_ros nodes (style.md: conversion lives in one module).

Every function here only converts units and containers; the maths lives in vsa_ros.core.
Sections are owned by the node that needs them; keep to your own section when adding functions.
"""

from __future__ import annotations

import math
from typing import Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import numpy.typing as npt
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker

from vsa_interfaces.msg import CartesianStiffness, JointReferences, VsaJointState

from vsa_ros.core import joint_naming
from vsa_ros.core.estimation import is_positive_definite
from vsa_ros.core.joint_naming import board_joints, DEFAULT_SCHEME, find_board
from vsa_ros.core.timebase import stamp_nanoseconds

FloatArray = npt.NDArray[np.float64]


def names_text(names: Sequence[str], limit: int = 5, width: int = 40) -> str:
    """
    Return a log-friendly list of names of bounded length: the first ``limit``, each cut.

    A message naming 3000 unknown joints made a 66 kB log line; this keeps any warning short.

    Parameters
    ----------
    names : sequence of str
        The names (any length).
    limit : int
        Names shown.
    width : int
        Characters shown of each name.

    """
    shown = [repr(n[:width] + ('...' if len(n) > width else '')) for n in list(names)[:limit]]
    more = len(names) - limit
    return '[' + ', '.join(shown) + (f', ... {more} more' if more > 0 else '') + ']'

# --------------------------------------------------------------------------------------------
# Stiffness verification (stiffness_estimator, vsa_sim): stamps, wrench, pose, K_c, ellipses
# --------------------------------------------------------------------------------------------


def stamp_to_seconds(stamp: Time) -> float:
    """
    Return a builtin_interfaces/Time as seconds [s].

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Stamp.

    """
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def stamp_to_nanoseconds(stamp: Time) -> int:
    """
    Return a builtin_interfaces/Time as integer nanoseconds [ns] (exact at epoch scale).

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Stamp.

    """
    return stamp_nanoseconds(stamp.sec, stamp.nanosec)


def seconds_to_stamp(seconds: float) -> Time:
    """
    Return seconds [s], >= 0, as a builtin_interfaces/Time.

    Parameters
    ----------
    seconds : float
        Time [s].

    """
    if not math.isfinite(seconds) or seconds < 0.0:
        raise ValueError(f'seconds must be finite and >= 0, got {seconds!r}')
    nanoseconds = int(round(seconds * 1e9))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def wrench_force_xy(msg: WrenchStamped) -> FloatArray:
    """
    Return the planar force (F_x, F_y) [N] of a WrenchStamped, shape (2,); may contain NaN.

    Parameters
    ----------
    msg : geometry_msgs.msg.WrenchStamped
        Wrench.

    """
    return np.array([msg.wrench.force.x, msg.wrench.force.y], dtype=float)


def pose_position_xy(msg: PoseStamped) -> FloatArray:
    """
    Return the planar position (x, y) [m] of a PoseStamped, shape (2,); may contain NaN.

    Parameters
    ----------
    msg : geometry_msgs.msg.PoseStamped
        Pose.

    """
    return np.array([msg.pose.position.x, msg.pose.position.y], dtype=float)


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """
    Return the unit quaternion (x, y, z, w) of a rotation by yaw [rad] about Z.

    Parameters
    ----------
    yaw : float
        Angle [rad].

    """
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def make_wrench(stamp: Time, frame_id: str, force: npt.ArrayLike,
                torque: npt.ArrayLike = (0.0, 0.0, 0.0)) -> WrenchStamped:
    """
    Return a WrenchStamped from force [N] and torque [N*m] 3-vectors (a 2-vector gets z = 0).

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp.
    frame_id : str
        Header frame.
    force : array_like, shape (2,) or (3,)
        Force [N].
    torque : array_like, shape (3,)
        Torque [N*m].

    """
    f = np.zeros(3)
    f_in = np.asarray(force, dtype=float)
    f[:f_in.shape[0]] = f_in
    m = np.asarray(torque, dtype=float)
    msg = WrenchStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = (float(v) for v in f)
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = (float(v) for v in m)
    return msg


def make_pose(stamp: Time, frame_id: str, position: npt.ArrayLike, yaw: float = 0.0
              ) -> PoseStamped:
    """
    Return a PoseStamped at planar position (x, y) [m] with orientation yaw [rad] about Z.

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp.
    frame_id : str
        Header frame.
    position : array_like, shape (2,)
        (x, y) [m]; z = 0.
    yaw : float
        Orientation about Z [rad].

    """
    p = np.asarray(position, dtype=float)
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.pose.position.x = float(p[0])
    msg.pose.position.y = float(p[1])
    q = yaw_quaternion(yaw)
    msg.pose.orientation.x, msg.pose.orientation.y = q[0], q[1]
    msg.pose.orientation.z, msg.pose.orientation.w = q[2], q[3]
    return msg


def stiffness_matrix(msg: CartesianStiffness) -> FloatArray:
    """
    Return K = [[k11, k12], [k12, k22]] [N/m] of a CartesianStiffness, shape (2, 2).

    Parameters
    ----------
    msg : vsa_interfaces.msg.CartesianStiffness
        Stiffness message.

    """
    return np.array([[msg.k11, msg.k12], [msg.k12, msg.k22]], dtype=float)


def make_cartesian_stiffness(stamp: Time, frame_id: str, matrix: npt.ArrayLike, source: str,
                             std_errors: npt.ArrayLike | None = None,
                             residual_rms: float = math.nan, r_squared: float = math.nan,
                             condition_number: float = math.nan, n_samples: int = 0,
                             orientation_error_deg: float = math.nan,
                             positive_definite: bool | None = None) -> CartesianStiffness:
    """
    Return a CartesianStiffness message; quality figures default to NaN (not applicable).

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp.
    frame_id : str
        Frame of the arm's base plane.
    matrix : array_like, shape (2, 2)
        Symmetric stiffness [N/m]; the upper triangle is used.
    source : str
        'commanded', 'estimated', 'true', ...
    std_errors : array_like, shape (3,), optional
        Standard errors of (k11, k12, k22) [N/m].
    residual_rms : float
        RMS of the force residuals [N].
    r_squared : float
        Fraction of force variance explained.
    condition_number : float
        Condition number of the design matrix.
    n_samples : int
        Samples the estimate uses.
    orientation_error_deg : float
        Major-axis angle to the reference matrix [deg].
    positive_definite : bool, optional
        Whether the matrix is a spring; None: checked here (``is_positive_definite``).

    """
    k = np.asarray(matrix, dtype=float)
    msg = CartesianStiffness()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.k11, msg.k12, msg.k22 = float(k[0, 0]), float(k[0, 1]), float(k[1, 1])
    std = (math.nan,) * 3 if std_errors is None else tuple(float(v) for v in std_errors)
    msg.std_k11, msg.std_k12, msg.std_k22 = std
    msg.residual_rms = float(residual_rms)
    msg.r_squared = float(r_squared)
    msg.condition_number = float(condition_number)
    msg.n_samples = int(n_samples)
    msg.orientation_error_deg = float(orientation_error_deg)
    msg.positive_definite = bool(is_positive_definite(k) if positive_definite is None
                                 else positive_definite)
    msg.source = source
    return msg


def ellipse_marker(stamp: Time, frame_id: str, namespace: str, marker_id: int,
                   centre: npt.ArrayLike, semi_axes: npt.ArrayLike, angle: float,
                   scale: float, thickness: float,
                   color: tuple[float, float, float, float]) -> Marker:
    """
    Return a flat CYLINDER marker drawing a stiffness ellipse.

    The cylinder's diameters are 2 * semi_axes * scale, i.e. ``scale`` metres of drawing per N/m
    of stiffness (a 300 N/m principal stiffness at scale 5e-4 m per N/m is a 15 cm semi-axis);
    non-positive semi-axes (not a spring) are drawn with a tiny diameter.

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp.
    frame_id : str
        Header frame.
    namespace : str
        Marker namespace ('estimated', 'commanded', ...).
    marker_id : int
        Marker id.
    centre : array_like, shape (2,)
        Ellipse centre (x, y) [m].
    semi_axes : array_like, shape (2,)
        Principal stiffnesses [N/m], major first (vsa_ros.core.estimation.ellipse).
    angle : float
        Major-axis angle from +X [rad].
    scale : float
        Drawing scale [m per N/m].
    thickness : float
        Cylinder height [m].
    color : tuple of 4 float
        RGBA in [0, 1].

    """
    c = np.asarray(centre, dtype=float)
    axes = np.maximum(np.asarray(semi_axes, dtype=float), 1e-6 / max(scale, 1e-300))
    msg = Marker()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.ns = namespace
    msg.id = int(marker_id)
    msg.type = Marker.CYLINDER
    msg.action = Marker.ADD
    msg.pose.position.x, msg.pose.position.y = float(c[0]), float(c[1])
    q = yaw_quaternion(angle)
    msg.pose.orientation.x, msg.pose.orientation.y = q[0], q[1]
    msg.pose.orientation.z, msg.pose.orientation.w = q[2], q[3]
    msg.scale.x = float(2.0 * axes[0] * scale)
    msg.scale.y = float(2.0 * axes[1] * scale)
    msg.scale.z = float(thickness)
    msg.color = ColorRGBA(r=float(color[0]), g=float(color[1]), b=float(color[2]),
                          a=float(color[3]))
    return msg


# --------------------------------------------------------------------------------------------
# qbmove_driver (sensor_msgs/JointState): joint states out, motor commands in
# --------------------------------------------------------------------------------------------
#
# qbmove_driver naming (architecture.md): per board `<name>_motor1`, `<name>_motor2`,
# `<name>_shaft`, or qbrobotics' `<name>_motor_1_joint` ... (vsa_ros.core.joint_naming); positions
# in rad, motor effort = motor current in A.


def driver_joint_names(board_names: Sequence[str], naming: str = DEFAULT_SCHEME) -> list[str]:
    """
    Return the joint state names of the driver: motor 1, motor 2, shaft of every board.

    Parameters
    ----------
    board_names : sequence of str
        Board names in bus order.
    naming : str
        Naming scheme, ``'vsa_ros'`` or ``'qbrobotics'`` (vsa_ros.core.joint_naming).

    """
    return joint_naming.joint_names(board_names, naming)


def joint_state_from_measurements(board_names: Sequence[str],
                                  positions: npt.ArrayLike,
                                  currents: npt.ArrayLike,
                                  stamp=None,
                                  msg: JointState | None = None,
                                  naming: str = DEFAULT_SCHEME) -> JointState:
    """
    Build the driver's JointState from one bus cycle.

    The shaft has no current sensor and its torque is not measured, so its effort is NaN
    ("not measured"); the official driver's mean of the two motor currents (qbmove-protocol.md
    §3.3) is a current, not a torque, and would mislead a consumer reading effort as N*m.
    Velocities are left empty: the v6 firmware never computes them (§8.2).

    Parameters
    ----------
    board_names : sequence of str
        Board names in bus order, n_boards of them.
    positions : array_like, shape (n_boards, 3)
        Motor 1, motor 2, shaft positions [rad]; NaN where a board did not answer.
    currents : array_like, shape (n_boards, 2)
        Motor currents [A]; NaN where not read.
    stamp : builtin_interfaces.msg.Time, optional
        Header stamp (time of the measurement).
    msg : JointState, optional
        A message to fill in place (reused to save allocations; its names are kept).
    naming : str
        Naming scheme of a new message's joints.

    """
    positions = np.asarray(positions, dtype=np.float64)
    currents = np.asarray(currents, dtype=np.float64)
    n = len(board_names)
    if positions.shape != (n, 3):
        raise ValueError(f'positions must have shape ({n}, 3), got {positions.shape}')
    if currents.shape != (n, 2):
        raise ValueError(f'currents must have shape ({n}, 2), got {currents.shape}')
    if msg is None:
        msg = JointState()
        msg.name = driver_joint_names(board_names, naming)
    if stamp is not None:
        msg.header.stamp = stamp
    effort = np.concatenate([currents, np.full((n, 1), np.nan)], axis=1)
    msg.position = positions.reshape(-1).tolist()
    msg.velocity = []
    msg.effort = effort.reshape(-1).tolist()
    return msg


def motor_command_index(board_names: Sequence[str]) -> dict[str, tuple[int, int]]:
    """
    Return the map motor joint name -> (board index, motor index 0|1) of motor commands.

    Both naming schemes are accepted (``<name>_motor1`` and ``<name>_motor_1_joint``).

    Parameters
    ----------
    board_names : sequence of str
        Board names in bus order.

    """
    return joint_naming.motor_index(board_names)


class CommandError(ValueError):
    """A motor command message that must be refused as a whole."""


def motor_commands_from_joint_state(msg: JointState, index: dict[str, tuple[int, int]],
                                    n_boards: int
                                    ) -> tuple[npt.NDArray[np.float64], list[str]]:
    """
    Return the motor references of a ``motor_commands`` JointState, and unknown names.

    Parameters
    ----------
    msg : JointState
        Names ``<name>_motor1``/``<name>_motor2`` and positions [rad], in any order and any
        subset of the boards.
    index : dict
        From ``motor_command_index``.
    n_boards : int
        Boards on the bus.

    Returns
    -------
    refs : ndarray, shape (n_boards, 2)
        References [rad]; NaN for motors the message does not name.
    unknown : list of str
        Names that are not motors of this driver (ignored).

    Raises
    ------
    CommandError
        Names and positions differ in length, a name repeats, or a named motor's position is
        NaN or infinite: the message changes nothing.

    """
    names = list(msg.name)
    values = list(msg.position)
    if len(names) != len(values):
        raise CommandError(f'motor command has {len(names)} names but {len(values)} positions')
    if len(set(names)) != len(names):
        raise CommandError('motor command names a joint twice')
    refs = np.full((n_boards, 2), np.nan)
    unknown = []
    for name, value in zip(names, values):
        where = index.get(name)
        if where is None:
            unknown.append(name)
            continue
        if not math.isfinite(value):
            raise CommandError(f'motor command for {names_text([name])} is {value}, not a '
                               'finite angle')
        refs[where] = value
    return refs, unknown


def motor_commands_to_joint_state(board_names: Sequence[str], refs: npt.ArrayLike,
                                  stamp=None) -> JointState:
    """
    Build a ``motor_commands`` JointState from references [rad], shape (n_boards, 2).

    Rows or entries that are NaN are left out (those motors keep their reference).

    Parameters
    ----------
    board_names : sequence of str
        Board names in bus order.
    refs : array_like, shape (n_boards, 2)
        Motor 1 and motor 2 references [rad].
    stamp : builtin_interfaces.msg.Time, optional
        Header stamp.

    """
    refs = np.asarray(refs, dtype=np.float64)
    n = len(board_names)
    if refs.shape != (n, 2):
        raise ValueError(f'refs must have shape ({n}, 2), got {refs.shape}')
    msg = JointState()
    if stamp is not None:
        msg.header.stamp = stamp
    for board, name in enumerate(board_names):
        for motor, joint in enumerate(board_joints(name).motors):
            if np.isfinite(refs[board, motor]):
                msg.name.append(joint)
                msg.position.append(float(refs[board, motor]))
    return msg


# --------------------------------------------------------------------------------------------
# lwpr_controller: driver joint states -> per-joint measurements, JointReferences, VsaJointState
# --------------------------------------------------------------------------------------------


class JointReferenceError(ValueError):
    """A joint_references message that must be refused as a whole."""


def joint_measurements_from_joint_state(msg: JointState, boards: Sequence[str]
                                        ) -> FloatArray:
    """
    Return each joint's measured (motor1, motor2, shaft, current1, current2) from joint_states.

    Parameters
    ----------
    msg : JointState
        The driver's message: ``<name>_motor1``, ``<name>_motor2``, ``<name>_shaft`` positions
        [rad], or qbrobotics' ``<name>_motor_1_joint``, ... (vsa_ros.core.joint_naming); motor
        efforts are currents [A].
    boards : sequence of str
        Joint (board) names, n_joints of them.

    Returns
    -------
    ndarray, shape (n_joints, 5)
        Positions [rad] and currents [A]; NaN for whatever the message does not carry (a joint
        it does not name, a board that did not answer, missing efforts).

    """
    position = dict(zip(msg.name, msg.position))
    effort = dict(zip(msg.name, msg.effort)) if len(msg.effort) == len(msg.name) else {}
    out = np.full((len(boards), 5), np.nan)
    for row, joint in enumerate(boards):
        found = find_board(position, joint)
        if found is None:
            continue
        motor1, motor2, shaft = found.measured
        out[row, 0] = position.get(motor1, math.nan)
        out[row, 1] = position.get(motor2, math.nan)
        out[row, 2] = position.get(shaft, math.nan)
        out[row, 3] = effort.get(motor1, math.nan)
        out[row, 4] = effort.get(motor2, math.nan)
    return out


def joint_references_from_msg(msg: JointReferences, joint_names: Sequence[str]
                              ) -> tuple[FloatArray, FloatArray]:
    """
    Return the position [rad] and stiffness [N*m/rad] references of a JointReferences message.

    Parameters
    ----------
    msg : JointReferences
        Names (empty: the controller's joint order) with positions and stiffnesses.
    joint_names : sequence of str
        The controller's joints.

    Returns
    -------
    positions, stiffnesses : ndarray, shape (n_joints,)
        NaN for joints the message does not name (they keep their previous reference).

    Raises
    ------
    JointReferenceError
        Lengths differ, a name repeats or is unknown, or a value is NaN or infinite.

    """
    names = list(msg.name) if len(msg.name) else list(joint_names)
    positions = list(msg.position)
    stiffnesses = list(msg.stiffness)
    if not (len(names) == len(positions) == len(stiffnesses)):
        raise JointReferenceError(f'joint_references has {len(names)} names, '
                                  f'{len(positions)} positions and {len(stiffnesses)} '
                                  'stiffnesses')
    if len(set(names)) != len(names):
        raise JointReferenceError('joint_references names a joint twice')
    index = {name: i for i, name in enumerate(joint_names)}
    unknown = [name for name in names if name not in index]
    if unknown:
        raise JointReferenceError(f'joint_references names unknown joints '
                                  f'{names_text(unknown)}')
    out_position = np.full(len(joint_names), np.nan)
    out_stiffness = np.full(len(joint_names), np.nan)
    for name, position, stiffness in zip(names, positions, stiffnesses):
        if not (math.isfinite(position) and math.isfinite(stiffness)):
            raise JointReferenceError(f'reference of {names_text([name])} is ({position}, '
                                      f'{stiffness}), not finite')
        out_position[index[name]] = position
        out_stiffness[index[name]] = stiffness
    return out_position, out_stiffness


#: Name of a board's stiffness joint [N*m/rad] in a JointTrajectory (this package's scheme).
STIFFNESS_SUFFIX = '_stiffness'


def joint_trajectory_from_msg(msg: JointTrajectory, boards: Sequence[str]
                              ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """
    Return the timed references of a JointTrajectory for the controller's boards.

    Joint names, per board: ``<board>``, ``<board>_shaft`` or ``<board>_shaft_joint`` for the
    shaft position [rad]; ``<board>_stiffness`` for the joint stiffness [N*m/rad], or qbrobotics'
    ``<board>_stiffness_preset_virtual_joint`` for a stiffness preset in [0, 1]. Velocities and
    accelerations are ignored: the references move linearly between points.

    Parameters
    ----------
    msg : JointTrajectory
        The trajectory.
    boards : sequence of str
        The controller's joints (board names).

    Returns
    -------
    times : ndarray, shape (n_points,)
        ``time_from_start`` of each point [s].
    positions, stiffnesses, presets : ndarray, shape (n_points, n_boards)
        NaN where the trajectory does not name it.

    Raises
    ------
    JointReferenceError
        No points, a name unknown or given twice, a board without a position, a point whose
        positions length differs from the names, or a non-finite value.

    """
    names = list(msg.joint_names)
    if not msg.points:
        raise JointReferenceError('joint_trajectory has no points')
    if len(set(names)) != len(names):
        raise JointReferenceError('joint_trajectory names a joint twice')
    column: dict[str, tuple[int, int]] = {}  # name -> (board index, 0 position|1 stiff|2 preset)
    for index, board in enumerate(boards):
        joints = board_joints(board, 'qbrobotics')
        for name in (board, board + '_shaft', joints.shaft):
            column[name] = (index, 0)
        column[board + STIFFNESS_SUFFIX] = (index, 1)
        column[joints.preset] = (index, 2)
    unknown = [name for name in names if name not in column]
    if unknown:
        raise JointReferenceError(f'joint_trajectory names unknown joints {names_text(unknown)}')
    given = [column[name] for name in names]
    for index in {board for board, _ in given}:
        kinds = [kind for board, kind in given if board == index]
        if kinds.count(0) != 1 or kinds.count(1) + kinds.count(2) > 1:
            named = [name for name, (board, _) in zip(names, given) if board == index]
            raise JointReferenceError(
                f'joint_trajectory must name one position joint and at most one stiffness '
                f'joint of {boards[index]}, got {named}')
    n_points, n_boards = len(msg.points), len(boards)
    times = np.empty(n_points)
    values = np.full((3, n_points, n_boards), np.nan)
    for row, point in enumerate(msg.points):
        if len(point.positions) != len(names):
            raise JointReferenceError(f'joint_trajectory point {row} has {len(point.positions)} '
                                      f'positions for {len(names)} joints')
        times[row] = point.time_from_start.sec + 1e-9 * point.time_from_start.nanosec
        for (board, kind), value in zip(given, point.positions):
            if not math.isfinite(value):
                raise JointReferenceError(f'joint_trajectory point {row} has {value} for '
                                          f'{boards[board]}, not finite')
            values[kind, row, board] = value
    return times, values[0], values[1], values[2]


def make_joint_references(names: Sequence[str], positions: npt.ArrayLike,
                          stiffnesses: npt.ArrayLike, stamp: Time | None = None
                          ) -> JointReferences:
    """
    Build a JointReferences message (positions [rad], stiffnesses [N*m/rad]).

    Parameters
    ----------
    names : sequence of str
        Joint names.
    positions, stiffnesses : array_like, shape (n,)
        References.
    stamp : builtin_interfaces.msg.Time, optional
        Header stamp.

    """
    msg = JointReferences()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(v) for v in np.asarray(positions, dtype=np.float64).ravel()]
    msg.stiffness = [float(v) for v in np.asarray(stiffnesses, dtype=np.float64).ravel()]
    return msg


def make_vsa_joint_state(stamp: Time | None, names: Sequence[str], state: npt.ArrayLike,
                         clamped: Sequence[bool], learning: Sequence[bool],
                         num_rfs: Sequence[int]) -> VsaJointState:
    """
    Build the controller's VsaJointState.

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time or None
        Header stamp.
    names : sequence of str
        Joint names, n of them.
    state : array_like, shape (n, 6)
        Per joint: measured position [rad], observed stiffness [N*m/rad], position and
        stiffness references, motor 1 and motor 2 references [rad]; NaN where unknown.
    clamped, learning : sequence of bool, length n
        Reference clamped; model learned from this cycle's sample.
    num_rfs : sequence of int, length n
        Receptive fields of each joint's model.

    """
    state = np.asarray(state, dtype=np.float64)
    if state.shape != (len(names), 6):
        raise ValueError(f'state must have shape ({len(names)}, 6), got {state.shape}')
    msg = VsaJointState()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.name = list(names)
    columns = [[float(v) for v in state[:, i]] for i in range(6)]
    (msg.position, msg.stiffness, msg.position_reference, msg.stiffness_reference,
     msg.motor1_reference, msg.motor2_reference) = columns
    msg.clamped = [bool(v) for v in clamped]
    msg.learning = [bool(v) for v in learning]
    msg.num_rfs = [int(v) for v in num_rfs]
    return msg
