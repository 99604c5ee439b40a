"""
The `stiffness_shaper` node: serves Cartesian stiffness shaping for a planar arm of VSA joints.

Service `~/shape_stiffness` (vsa_interfaces/srv/ShapeStiffness) runs
`vsa_ros.core.shaping.shape_stiffness`; with `apply` the solution goes out on `joint_references`
(vsa_interfaces/msg/JointReferences) for the controller. Every answered request also publishes the
achieved Cartesian stiffness of the solution on `commanded_stiffness`
(vsa_interfaces/msg/CartesianStiffness) and an RViz ellipse on `commanded_stiffness_marker`.
At start it publishes the arm's URDF, generated from `link_lengths`, on `robot_description`
(std_msgs/String, latched), for robot_state_publisher and RViz.

A request never crashes or holds the node: malformed targets (NaN, non-positive stiffness, wrong
number of initial positions, positions beyond the joint limits, n_starts beyond the parameter's
bound) and unreachable ones are answered with success=false and a message.  Every solve has a
time budget (``solve_time_budget``) after which it answers with the best solution found and status
``time_budget``; a solve also stops as soon as the node shuts down, so SIGINT is never held up.

"""

from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from visualization_msgs.msg import Marker
from vsa_interfaces.msg import CartesianStiffness, JointReferences
from vsa_interfaces.srv import ShapeStiffness

from vsa_ros.core.estimation import ellipse
from vsa_ros.core.joint_naming import board_joints, check_scheme
from vsa_ros.core.kinematics import PlanarArm
from vsa_ros.core.parameter_spec import check_settings, setting
from vsa_ros.core.shaping import shape_stiffness, STATUS_TIME_BUDGET
from vsa_ros.core.urdf import planar_arm_urdf
from vsa_ros.nodes.conversions import ellipse_marker, make_cartesian_stiffness
from vsa_ros.nodes.parameters import declare_and_read_settings
from vsa_ros.nodes.runner import spin_node

#: Upper bound of n_starts, as parameter and in a request.
MAX_STARTS = 1000

#: Latched topics: a late subscriber (RViz, the estimator) still gets the last command.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


@dataclasses.dataclass(frozen=True)
class StiffnessShaperConfig:
    """
    The shaper's parameters, validated together.

    The fields that are not read-only (``n_starts``, ``solve_time_budget``,
    ``position_tolerance``, ``objective_tolerance``, ``marker_scale``) hold their start values:
    they may change at run time within their ranges, so the node reads their live parameter
    for every request.
    """

    link_lengths: tuple[float, ...] = setting(
        (0.1, 0.1, 0.1, 0.1), 'Link lengths from the base to the end effector.', unit='m')
    joint_names: tuple[str, ...] = setting(
        ('qbmove1', 'qbmove2', 'qbmove3', 'qbmove4'),
        'Joint names, base first, as the controller knows them; one per link.')
    joint_position_limits: tuple[float, ...] = setting(
        (-math.pi, math.pi), 'Joint position limits: (low, high) for all joints, or 2 values '
                             'per joint.', unit='rad')
    joint_stiffness_limits: tuple[float, ...] = setting(
        (0.5, 13.0), 'Joint stiffness limits: (low, high) for all joints, or 2 per joint.',
        unit='N*m/rad')
    initial_stiffness: float = setting(
        5.0, 'Joint stiffness the first solve starts from.', unit='N*m/rad',
        bounds=(0.01, 1e4))
    initial_positions: tuple[float, ...] = setting(
        (0.5, 0.5, 0.5, 0.5), 'Joint positions the first solve starts from when a request '
                              'gives none.', unit='rad')
    n_starts: int = setting(
        10, 'Local solves per request when the request asks for the default (n_starts = 0); 1 '
            'is a single local solve from the start configuration. Also the bound of a '
            "request's own n_starts.", bounds=(1, MAX_STARTS), read_only=False)
    solve_time_budget: float = setting(
        5.0, 'Wall time a request may take; then it is answered with the best solution found '
             "and status 'time_budget'.", unit='s', bounds=(0.01, 600.0), read_only=False)
    position_tolerance: float = setting(
        1e-6, 'Position error accepted as success.', unit='m', bounds=(1e-12, 0.01),
        read_only=False)
    objective_tolerance: float = setting(
        1e-6, 'Eq. 13 norm accepted as success.', unit='N/m', bounds=(1e-12, 1e3),
        read_only=False)
    frame_id: str = setting(
        'base_link', 'Frame of the arm base, for the published stiffness and marker.')
    marker_scale: float = setting(
        0.0005, 'Ellipse marker size per unit of stiffness.', unit='m per N/m',
        bounds=(1e-9, 1.0), read_only=False)
    joint_naming: str = setting(
        'vsa_ros', "Shaft joint names of robot_description, as the driver's joint_naming: "
                   "'vsa_ros' (<name>_shaft) or 'qbrobotics' (<name>_shaft_joint).")

    def __post_init__(self) -> None:
        for name in ('link_lengths', 'joint_names', 'joint_position_limits',
                     'joint_stiffness_limits', 'initial_positions'):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        check_settings(self)
        check_scheme(self.joint_naming)


class StiffnessShaperNode(Node):
    """Serve `~/shape_stiffness` for a planar arm described by the node's parameters."""

    def __init__(self, **kwargs) -> None:
        super().__init__('stiffness_shaper', **kwargs)
        self.config = declare_and_read_settings(self, StiffnessShaperConfig)
        self._arm = self._arm_from_parameters()
        self._joint_names = list(self.config.joint_names)
        if len(self._joint_names) != self._arm.n_joints:
            raise ValueError(f'joint_names has {len(self._joint_names)} names for '
                             f'{self._arm.n_joints} links')
        self._frame_id = self.config.frame_id
        initial = np.asarray(self.config.initial_positions, dtype=float)
        if initial.shape != (self._arm.n_joints,) or not self._within_joint_limits(initial):
            raise ValueError(f'initial_positions must be {self._arm.n_joints} values within '
                             f'joint_position_limits [rad], got {initial.tolist()[:8]}')
        stiffness0 = self.config.initial_stiffness
        # The warm start: the last solution, so consecutive targets move the arm continuously.
        self._lock = threading.Lock()
        self._q_last = np.clip(initial, self._arm.joint_limits[:, 0], self._arm.joint_limits[:, 1])
        self._k_last = np.full(self._arm.n_joints, stiffness0)

        self._references_pub = self.create_publisher(JointReferences, 'joint_references', 10)
        self._stiffness_pub = self.create_publisher(
            CartesianStiffness, 'commanded_stiffness', LATCHED_QOS)
        self._marker_pub = self.create_publisher(Marker, 'commanded_stiffness_marker',
                                                 LATCHED_QOS)
        self._service = self.create_service(ShapeStiffness, '~/shape_stiffness', self._on_shape)
        # The arm for robot_state_publisher and RViz, latched like ros2's robot_description.
        naming = self.config.joint_naming
        self.robot_description = planar_arm_urdf(
            self._arm.link_lengths.tolist(),
            [board_joints(name, naming).shaft for name in self._joint_names],
            base_frame=self._frame_id,
            joint_limits=(float(self._arm.joint_limits[:, 0].min()),
                          float(self._arm.joint_limits[:, 1].max())))
        self._description_pub = self.create_publisher(String, 'robot_description', LATCHED_QOS)
        self._description_pub.publish(String(data=self.robot_description))
        self.get_logger().info(
            f'stiffness_shaper ready: {self._arm.n_joints} links '
            f'{self._arm.link_lengths.tolist()} m, joints {self._joint_names}')

    def _within_joint_limits(self, q: np.ndarray) -> bool:
        limits = self._arm.joint_limits
        return bool(np.all(np.isfinite(q)) and np.all(q >= limits[:, 0])
                    and np.all(q <= limits[:, 1]))

    def _arm_from_parameters(self) -> PlanarArm:
        links = np.asarray(self.config.link_lengths, dtype=float)
        n_joints = links.size

        def limits(name: str) -> np.ndarray:
            values = np.asarray(getattr(self.config, name), dtype=float)
            if values.size == 2:
                return np.tile(values, (n_joints, 1))
            if values.size == 2 * n_joints:
                return values.reshape(n_joints, 2)
            raise ValueError(f'{name} needs 2 values or 2 per joint ({2 * n_joints}), '
                             f'got {values.size}')

        return PlanarArm(links, limits('joint_position_limits'), limits('joint_stiffness_limits'))

    def _on_shape(self, request: ShapeStiffness.Request,
                  response: ShapeStiffness.Response) -> ShapeStiffness.Response:
        response.joint_names = self._joint_names
        try:
            return self._shape(request, response)
        except ValueError as error:  # malformed request: answer, change nothing
            response.success = False
            response.status = 'refused'
            response.message = f'refused: {error}'
        except Exception as error:  # noqa: B902 - a request must never take the node down
            self.get_logger().error(f'shape_stiffness failed: {error!r}')
            response.success = False
            response.status = 'refused'
            response.message = f'internal error: {error!r}'
        return response

    def _shape(self, request: ShapeStiffness.Request,
               response: ShapeStiffness.Response) -> ShapeStiffness.Response:
        target_position = (request.target_x, request.target_y)
        # An axis with weight 0 (one-axis shaping, Table 1) may leave its target at the
        # message default 0: shape_stiffness ignores it.
        kx, ky = request.target_kx, request.target_ky
        if request.full_matrix:
            target_stiffness = [[kx, request.target_kxy], [request.target_kxy, ky]]
        else:
            target_stiffness = (kx, ky)
        n_starts = int(request.n_starts) or int(self.get_parameter('n_starts').value)
        if not 0 <= request.n_starts <= MAX_STARTS:
            raise ValueError(f'n_starts must be in 0..{MAX_STARTS} (0: the parameter), got '
                             f'{request.n_starts}')
        with self._lock:
            if len(request.initial_positions):
                q0 = np.asarray(request.initial_positions, dtype=float)
                if q0.shape != (self._arm.n_joints,):
                    raise ValueError(f'initial_positions needs {self._arm.n_joints} values, '
                                     f'got {q0.size}')
                if not self._within_joint_limits(q0):
                    raise ValueError('initial_positions must be finite and within the joint '
                                     f'limits {self._arm.joint_limits.tolist()} rad')
            else:
                q0 = self._q_last
            k0 = self._k_last
        result = shape_stiffness(
            self._arm, target_position, target_stiffness,
            weights=(request.weight_x, request.weight_y), q0=q0, k0=k0, n_starts=n_starts,
            position_tol=float(self.get_parameter('position_tolerance').value),
            objective_tol=float(self.get_parameter('objective_tolerance').value),
            time_budget=float(self.get_parameter('solve_time_budget').value),
            # SIGINT shuts the context down; the solve then ends at its next iteration.
            should_stop=lambda: not self.context.ok())
        if result.status == STATUS_TIME_BUDGET:
            self.get_logger().warning(f'shape_stiffness: {result.message}')

        response.success = bool(result.success)
        response.message = result.message
        response.status = result.status
        response.joint_positions = result.q.tolist()
        response.joint_stiffnesses = result.k.tolist()
        response.achieved_x, response.achieved_y = (float(v) for v in result.position)
        response.k11 = float(result.stiffness[0, 0])
        response.k12 = float(result.stiffness[0, 1])
        response.k22 = float(result.stiffness[1, 1])
        response.objective = float(result.norm)
        response.position_error = float(result.position_error)
        response.solve_time = float(result.solve_time)
        response.n_starts = int(result.n_starts)
        if result.n_starts == 0:  # rejected before solving: nothing to warm start from
            return response
        with self._lock:
            self._q_last, self._k_last = result.q.copy(), result.k.copy()
        stamp = self.get_clock().now().to_msg()
        if request.apply:
            if result.success:
                references = JointReferences()
                references.header.stamp = stamp
                references.header.frame_id = self._frame_id
                references.name = self._joint_names
                references.position = result.q.tolist()
                references.stiffness = result.k.tolist()
                self._references_pub.publish(references)
                response.applied = True
            else:
                response.message += '; not applied (no successful solution)'
        if result.success and np.all(np.isfinite(result.stiffness)):
            self._stiffness_pub.publish(make_cartesian_stiffness(
                stamp, self._frame_id, result.stiffness, 'commanded'))
            semi_axes, angle = ellipse(result.stiffness)
            self._marker_pub.publish(ellipse_marker(
                stamp, self._frame_id, 'commanded', 0, result.position, semi_axes, angle,
                scale=float(self.get_parameter('marker_scale').value), thickness=0.002,
                color=(0.1, 0.4, 1.0, 0.6)))
        return response


def main(args: list[str] | None = None) -> None:
    """Run the stiffness_shaper node until shutdown."""
    spin_node(StiffnessShaperNode, args)


if __name__ == '__main__':
    main()
