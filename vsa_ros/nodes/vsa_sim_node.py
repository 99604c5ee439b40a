"""
vsa_sim: simulated hardware for the whole pipeline (architecture.md, nodes table).

N simulated qbmove boards (vsa_ros/sim/qbmove_board.py) are served on pseudo-terminals
(vsa_ros/sim/pty_bus.py) so qbmove_driver opens them like USB ports; their shafts are the joints
of the planar arm (vsa_ros/sim/arm.py), and a perturbing robot with an F/T sensor
(vsa_ros/sim/perturber.py) can push the end effector for the verification experiment
(method.md eq. 16-21). The bus's physics thread steps every board at 1 kHz in real time; the first
joint's board updates the arm's loads (J^T F) at the start of each of its cycles.

Publishes
    ``wrench`` (geometry_msgs/WrenchStamped, while perturbing): the F/T reading of the force the
    perturber applies *to* the end effector, in ``frame_id`` (the arm's base frame) [N, N*m],
    with the sensor's noise and constant bias;
    ``pose`` (geometry_msgs/PoseStamped, while perturbing): the end effector's true pose, with
    the same stamp as the wrench it goes with;
    ``true_stiffness`` (vsa_interfaces/CartesianStiffness, source "true"): eq. 10 at the
    boards' true shaft angles and spring stiffnesses, for verification;
    ``true_joint_state`` (vsa_interfaces/VsaJointState): each joint's true angle (host frame)
    and true joint stiffness (eq. 5 with the board's real springs), named as qbmove_driver
    names the boards by default (``qbmove<ID>``), for scoring a controller's tracking; the
    controller's own ``vsa_state`` only has what the sensors measure;
    ``/diagnostics`` (diagnostic_msgs/DiagnosticArray, every ``diagnostics_period`` s of steady
    time): one status per port, WARN while the boards' simulated time lags wall time by more
    than ``LAG_WARNING`` or cycles were skipped since the last report (a loaded machine: the
    boards then run slower than real ones), with the lag, the skipped cycles, replies and bus
    collisions as values.
Services
    ``~/perturb`` (std_srvs/SetBool): start (true) or stop (false) the perturbation. Starting
    centres the random motion on the end effector's present position.
Ports
    The pty paths are logged, printed to stdout as one JSON line by ``main()``, and written to
    ``ports_file`` (JSON) when set; the file is removed at shutdown.

Joint angles (``initial_positions``, the pose and the true stiffness) are in the host's frame,
the shaft angles the driver reads over the wire: on FW-ADV boards (``flavor`` 'ADV', the default)
they are the negated internal encoder angles (qbmove-protocol.md §3.5), so a positive command
turns the simulated joint positively, as on a real arm whose user defines the joint's direction by
what the host reads (vsa_ros/sim/arm.py, ``SimulatedArm.directions``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import SetBool
from vsa_interfaces.msg import CartesianStiffness, VsaJointState

from vsa_ros.core.atomic_file import write_text_atomically
from vsa_ros.core.kinematics import SingularConfigurationError
from vsa_ros.core.parameter_spec import check_settings, setting
from vsa_ros.io.driver_config import default_joint_names
from vsa_ros.nodes.conversions import (
    make_cartesian_stiffness, make_pose, make_vsa_joint_state, make_wrench)
from vsa_ros.nodes.parameters import declare_and_read_settings
from vsa_ros.nodes.runner import spin_node
from vsa_ros.sim.arm import (
    asymmetric_springs,
    CoupledBoard,
    DEFAULT_LINK_INERTIA,
    motor_positions_for,
    SimulatedArm,
)
from vsa_ros.sim.perturber import (
    ARTICLE_AMPLITUDE,
    ContactModel,
    ForceTorqueSensor,
    Perturber,
    RandomPerturbation,
)
from vsa_ros.sim.pty_bus import PtyBus
from vsa_ros.sim.qbmove_board import BoardConfig
from vsa_ros.sim.qbmove_physics import QbmovePhysicsParams

#: Default joint positions [rad] (the article's initial configuration of case T2-4) for 4 joints.
DEFAULT_POSITIONS_4 = (0.3224, 0.0336, 0.3768, 1.3664)
#: Default joint stiffness [N*m/rad], the article's initial joint stiffness (method.md).
DEFAULT_STIFFNESS = 5.0
#: Lag of simulated behind wall time [s] from which /diagnostics warns: ten firmware cycles.
LAG_WARNING = 0.01


@dataclasses.dataclass(frozen=True)
class VsaSimConfig:
    """
    The simulator's parameters (all read-only), validated together.

    The per-board arrays left unset (empty) are filled in: ``board_ids`` 1..n_boards,
    ``asymmetry`` 0, ``initial_positions`` the article's T2-4 start for 4 joints (else 0.3 rad),
    ``initial_stiffness`` the article's 5 N*m/rad.
    """

    n_boards: int = setting(4, 'Number of boards = arm joints.', bounds=(1, 16))
    board_ids: tuple[int, ...] = setting(
        (), 'Device ID of each board, 1..255; unset: 1..n_boards.', kind='integer_array',
        unset=True)
    asymmetry: tuple[float, ...] = setting(
        (), 'Per board, relative spring k difference: k(1 + a), k(1 - a); unset: 0.',
        kind='double_array', unset=True)
    seed: int = setting(
        0, 'Seed of the noise, bias and perturbation.', bounds=(0, 2**31 - 1))
    flavor: str = setting('ADV', "Board firmware: 'ADV' or 'MMP'.")
    link_dir: str = setting(
        '', 'Directory of the pty symlinks qbmove<N>; empty: a private temporary one.')
    one_bus: bool = setting(
        False, 'All boards on one pty (an RS-485 chain) instead of one pty per board.')
    bus_collisions: bool = setting(
        True, 'Garble the replies of several boards to one request (broadcast ID 0, ?CR LF), '
              'as on RS-485; false: back to back.')
    diagnostics_period: float = setting(
        1.0, 'Time between /diagnostics messages.', unit='s', bounds=(0.05, 60.0))
    ports_file: str = setting('', 'Write the pty paths to this JSON file; empty: do not.')
    link_length: float = setting(0.1, 'Length of every link.', unit='m', bounds=(1e-3, 10.0))
    link_inertia: float = setting(
        DEFAULT_LINK_INERTIA, 'Inertia lumped on each shaft.', unit='kg*m^2',
        bounds=(1e-5, 10.0))
    initial_positions: tuple[float, ...] = setting(
        (), 'Initial joint angles as the host reads them; unset: the article T2-4 start (4 '
            'joints) or 0.3.', kind='double_array', unit='rad', unset=True)
    initial_stiffness: tuple[float, ...] = setting(
        (), f'Initial joint stiffness per board; unset: {DEFAULT_STIFFNESS:g} (the article).',
        kind='double_array', unit='N*m/rad', unset=True)
    frame_id: str = setting('base_link', 'Frame of wrench, pose, stiffness.')
    publish_rate: float = setting(
        200.0, 'Wrench and pose rate while perturbing.', unit='Hz', bounds=(1.0, 1000.0))
    true_stiffness_rate: float = setting(
        10.0, 'true_stiffness rate.', unit='Hz', bounds=(0.1, 1000.0))
    true_joint_state_rate: float = setting(
        10.0, 'true_joint_state rate.', unit='Hz', bounds=(0.1, 1000.0))
    perturb_on_start: bool = setting(False, 'Start perturbing at once.')
    perturbation_amplitude: float = setting(
        0.01, f'Largest excursion each way along X and Y; the article: at most '
              f'{ARTICLE_AMPLITUDE:g}.', unit='m', bounds=(1e-4, ARTICLE_AMPLITUDE))
    move_duration: float = setting(
        0.6, 'Duration of one minimum-jerk move between random waypoints.', unit='s',
        bounds=(0.01, 100.0))
    dwell_duration: float = setting(
        0.2, 'Hold at each waypoint.', unit='s', bounds=(0.0, 100.0))
    contact_stiffness: float = setting(
        1.0e4, 'Perturber contact stiffness.', unit='N/m', bounds=(10.0, 1.0e5))
    contact_damping: float = setting(
        10.0, 'Perturber contact damping.', unit='N*s/m', bounds=(0.0, 1.0e3))
    force_noise_std: float = setting(
        0.05, 'F/T force noise per axis.', unit='N', bounds=(0.0, 10.0))
    torque_noise_std: float = setting(
        0.002, 'F/T torque noise per axis.', unit='N*m', bounds=(0.0, 1.0))
    force_bias: tuple[float, ...] = setting(
        (), 'F/T force bias (x, y, z); unset: drawn with bias_std.', kind='double_array',
        unit='N', unset=True)
    bias_std: float = setting(
        0.3, 'Standard deviation of a drawn bias.', unit='N', bounds=(0.0, 10.0))

    def __post_init__(self) -> None:
        check_settings(self)
        n = self.n_boards

        def per_board(name: str, default: list[Any]) -> tuple[Any, ...]:
            value = tuple(getattr(self, name))
            if not value:
                value = tuple(default)
            elif len(value) != n:
                raise ValueError(f'{name} must have n_boards = {n} values, got {len(value)}')
            object.__setattr__(self, name, value)
            return value

        ids = per_board('board_ids', list(range(1, n + 1)))
        if not all(1 <= v <= 255 for v in ids) or len(set(ids)) != n:
            raise ValueError(f'board_ids must be {n} distinct IDs in 1..255, got {list(ids)}')
        asymmetry = per_board('asymmetry', [0.0] * n)
        if not all(math.isfinite(a) and -1.0 < a < 1.0 for a in asymmetry):
            raise ValueError(f'asymmetry must be in (-1, 1), got {list(asymmetry)}')
        default_q = list(DEFAULT_POSITIONS_4) if n == 4 else [0.3] * n
        positions = per_board('initial_positions', default_q)
        if not all(math.isfinite(v) and abs(v) < math.pi for v in positions):
            raise ValueError('initial_positions must be finite angles within +-pi [rad]')
        stiffness = per_board('initial_stiffness', [DEFAULT_STIFFNESS] * n)
        if not all(math.isfinite(v) and v > 0 for v in stiffness):
            raise ValueError('initial_stiffness must be positive [N*m/rad]')
        if self.flavor not in ('ADV', 'MMP'):
            raise ValueError(f"flavor must be 'ADV' or 'MMP', got {self.flavor!r}")
        bias = tuple(self.force_bias)
        if bias and (len(bias) != 3 or not all(math.isfinite(v) for v in bias)):
            raise ValueError(f'force_bias must be unset or 3 finite forces [N], got {list(bias)}')
        object.__setattr__(self, 'force_bias', bias)


class VsaSimNode(Node):
    """
    Simulated qbmove boards on ptys, the arm they form and the perturbing robot.

    Parameters
    ----------
    **kwargs
        Passed to rclpy's Node (``context=``, ``parameter_overrides=``, ...).

    Raises
    ------
    ValueError
        On an invalid parameter value, naming the parameter.

    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('vsa_sim', **kwargs)
        self._bus: PtyBus | None = None
        self._ports_file = ''
        p = declare_and_read_settings(self, VsaSimConfig)
        self.config = p
        n = p.n_boards

        boards = []
        for i in range(n):
            springs = asymmetric_springs(p.asymmetry[i])
            physics = QbmovePhysicsParams(springs=springs, shaft_inertia=p.link_inertia)
            config = BoardConfig(device_id=p.board_ids[i], flavor=p.flavor,
                                 physics=physics, seed=p.seed + i)
            # initial_positions are host-frame joint angles: the motors' internal angles hold
            # the shaft at direction * q (-q on FW-ADV, §3.5).
            direction = -1.0 if config.sign_quirk else 1.0
            motors = motor_positions_for(springs, direction * p.initial_positions[i],
                                         p.initial_stiffness[i])
            boards.append(CoupledBoard(dataclasses.replace(config, motor_positions=motors)))
        self.arm = SimulatedArm(boards, [p.link_length] * n)
        self._sensor = ForceTorqueSensor(
            force_noise_std=p.force_noise_std, torque_noise_std=p.torque_noise_std,
            force_bias=p.force_bias or None, bias_std=p.bias_std, seed=p.seed)
        self._contact = ContactModel(p.contact_stiffness, p.contact_damping)
        self._perturbation_count = 0

        link_dir = p.link_dir or None
        if link_dir is not None:
            os.makedirs(link_dir, exist_ok=True)
        self._bus = PtyBus(link_dir=link_dir, collisions=p.bus_collisions)
        try:
            groups = [boards] if p.one_bus else [[b] for b in boards]
            self.ports_info = []
            for index, group in enumerate(groups):
                port = self._bus.add_port(group, name=f'qbmove{index}')
                self.ports_info.append({'path': port.path, 'device_path': port.device_path,
                                        'board_ids': [b.device_id for b in group]})
            self.arm.locks = [port.lock for port in self._bus.ports]
            self.arm.attach_to_board_cycles()
            self._bus.start()
            self._write_ports_file(p.ports_file)
        except BaseException:
            # Never leave threads or ptys behind a failed construction.
            self._bus.stop()
            self._bus = None
            raise
        for info in self.ports_info:
            self.get_logger().info(f'boards {info["board_ids"]} on {info["path"]} '
                                   f'({info["device_path"]})')

        self._wrench_pub = self.create_publisher(WrenchStamped, 'wrench', 100)
        self._pose_pub = self.create_publisher(PoseStamped, 'pose', 100)
        self._true_pub = self.create_publisher(CartesianStiffness, 'true_stiffness', 10)
        self._true_joint_pub = self.create_publisher(VsaJointState, 'true_joint_state', 10)
        self._joint_names = default_joint_names(p.board_ids)
        self.create_service(SetBool, '~/perturb', self._on_perturb)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._reported_skips = [0] * len(self._bus.ports)
        # Steady time: a lagging simulation must still be reported.  The clock is kept: the
        # timer's wake-ups live in it.
        self._steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(p.diagnostics_period, self._publish_diagnostics,
                          clock=self._steady_clock)
        self.create_timer(1.0 / p.publish_rate, self._on_sample)
        self.create_timer(1.0 / p.true_stiffness_rate, self._on_true_stiffness)
        self.create_timer(1.0 / p.true_joint_state_rate, self._on_true_joint_state)
        if p.perturb_on_start:
            self.start_perturbation()

    def _write_ports_file(self, path: str) -> None:
        if not path:
            return
        content = {'ports': self.ports_info, 'link_lengths': [self.config.link_length] *
                   self.arm.n_joints, 'frame_id': self.config.frame_id}
        directory = os.path.dirname(os.path.abspath(path))
        os.makedirs(directory, exist_ok=True)
        # Atomic: a reader polling for the file never sees it half written.
        write_text_atomically(path, json.dumps(content, indent=2))
        self._ports_file = path

    # -- perturbation -----------------------------------------------------------------------

    @property
    def perturbing(self) -> bool:
        """Return whether the perturbation experiment runs."""
        return self.arm.perturbing

    def start_perturbation(self) -> None:
        """Bring the perturber into contact, centred on the end effector's present position."""
        p = self.config
        with self.arm.locked():
            centre = self.arm.kinematics.fk(self.arm.joint_positions)
            motion = RandomPerturbation(
                centre, amplitude=p.perturbation_amplitude, move_duration=p.move_duration,
                dwell_duration=p.dwell_duration, seed=p.seed + self._perturbation_count)
            self._perturbation_count += 1
            self.arm.perturber = Perturber(motion, self._contact, self._sensor)
            self.arm.start_perturbation()
        self.get_logger().info(f'perturbing around ({centre[0]:.4f}, {centre[1]:.4f}) m, '
                               f'+-{p.perturbation_amplitude} m')

    def stop_perturbation(self) -> None:
        """Withdraw the perturber."""
        with self.arm.locked():
            self.arm.stop_perturbation()

    def _on_perturb(self, request: SetBool.Request, response: SetBool.Response
                    ) -> SetBool.Response:
        if request.data:
            if self.perturbing:
                response.message = 'already perturbing'
            else:
                self.start_perturbation()
                response.message = 'perturbation started'
        else:
            self.stop_perturbation()
            response.message = 'perturbation stopped'
        response.success = True
        return response

    # -- publishing -------------------------------------------------------------------------

    def _on_sample(self) -> None:
        if not self.perturbing:
            return
        with self.arm.locked():
            q = self.arm.joint_positions
            force = self.arm.contact_force.copy()
        position = self.arm.kinematics.fk(q)
        yaw = float(np.sum(q))
        measured_force, measured_torque = self._sensor.measure(force)
        stamp = self.get_clock().now().to_msg()
        frame = self.config.frame_id
        self._pose_pub.publish(make_pose(stamp, frame, position, yaw))
        self._wrench_pub.publish(make_wrench(stamp, frame, measured_force, measured_torque))

    def _on_true_stiffness(self) -> None:
        try:
            matrix = self.arm.true_cartesian_stiffness()
        except SingularConfigurationError as exc:
            self.get_logger().warning(f'no true stiffness: {exc}', throttle_duration_sec=5.0)
            return
        self._true_pub.publish(make_cartesian_stiffness(
            self.get_clock().now().to_msg(), self.config.frame_id, matrix, 'true'))

    def _on_true_joint_state(self) -> None:
        with self.arm.locked():
            positions = self.arm.joint_positions
            stiffness = np.array([physics.stiffness for physics in self.arm.physics])
        state = np.full((len(positions), 6), np.nan)
        state[:, 0], state[:, 1] = positions, stiffness
        n = len(positions)
        self._true_joint_pub.publish(make_vsa_joint_state(
            self.get_clock().now().to_msg(), self._joint_names, state, [False] * n,
            [False] * n, [0] * n))

    # -- diagnostics ------------------------------------------------------------------------

    def diagnostics(self) -> list[DiagnosticStatus]:
        """Return one status per port, saying whether simulated time keeps up with wall time."""
        bus = self._bus
        if bus is None:
            return []
        statuses = []
        lag = bus.lag
        for index, (port, info) in enumerate(zip(bus.ports, self.ports_info)):
            stats = port.stats
            new_skips = stats.cycles_skipped - self._reported_skips[index]
            self._reported_skips[index] = stats.cycles_skipped
            status = DiagnosticStatus(name=f'{self.get_name()}: {os.path.basename(port.path)}',
                                      hardware_id=port.path)
            if new_skips > 0 or lag > LAG_WARNING:
                status.level = DiagnosticStatus.WARN
                status.message = (f'simulated time behind wall time: lag {lag * 1e3:.1f} ms, '
                                  f'{new_skips} cycles skipped since the last report')
            else:
                status.level = DiagnosticStatus.OK
                status.message = f'real time (lag {lag * 1e3:.1f} ms)'
            values = {'board_ids': info['board_ids'], 'cycles': bus.cycles,
                      'lag_ms': round(lag * 1e3, 3), 'max_lag_ms': round(stats.max_lag * 1e3, 3),
                      'cycles_skipped': stats.cycles_skipped, 'replies': stats.replies,
                      'collisions': stats.collisions, 'errors': stats.errors}
            status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
            statuses.append(status)
        return statuses

    def _publish_diagnostics(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = self.diagnostics()
        self._diag_pub.publish(msg)

    # -- shutdown ---------------------------------------------------------------------------

    def destroy_node(self) -> None:
        """Stop the boards (threads, ptys, symlinks), remove the ports file, destroy the node."""
        if self._bus is not None:
            self._bus.stop()
            self._bus = None
        if self._ports_file and os.path.exists(self._ports_file):
            os.unlink(self._ports_file)
            self._ports_file = ''
        super().destroy_node()


def _print_ports(node: VsaSimNode) -> None:
    # The user's (or a script's) way to find the ports: one JSON line on stdout.
    sys.stdout.write(json.dumps({'ports': node.ports_info}) + '\n')
    sys.stdout.flush()


def main(args: list[str] | None = None) -> None:
    """Run vsa_sim until shutdown; print the pty paths as one JSON line on stdout."""
    spin_node(VsaSimNode, args, on_start=_print_ports)


if __name__ == '__main__':
    main()
