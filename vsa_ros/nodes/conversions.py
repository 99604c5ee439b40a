"""
Message <-> numpy conversions of the vsa_ros nodes (style.md: conversion lives in one module).

Every function here only converts units and containers; the maths lives in vsa_ros.core.
Sections are owned by the node that needs them; keep to your own section when adding functions.
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import numpy.typing as npt
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker

from vsa_interfaces.msg import CartesianStiffness

FloatArray = npt.NDArray[np.float64]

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
                             orientation_error_deg: float = math.nan) -> CartesianStiffness:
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
