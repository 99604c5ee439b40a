"""
The simulated planar VSA arm: N qbmove shafts coupled through the arm's kinematics.

Joint i of the arm is the output shaft of one simulated qbmove: a `QbmoveBoard` (firmware and
physics, as served on a pty) or a bare `QbmovePhysics`. The joint angle is the shaft angle in the
frame the host reads (method.md eq. 7-9), q_i = d_i x_i, with x_i the shaft angle in the board's
internal encoder frame and d_i the joint's direction: -1 for a board with the FW-ADV sign quirk
(qbmove-protocol.md §3.5: references stored negated and measurements sent negated, so the host's
frame is the mirror of the internal one), +1 otherwise and for bare physics (unless given). A user
of a real arm defines a joint's positive direction by what the host reads, so the simulated arm
does too: commanding +q through the driver puts the arm where PlanarArm.fk(+q) says, on ADV and
MMP boards alike. The arm couples the boards statically through the Jacobian: a force F applied
to the end effector (EE) loads shaft i with the external torque d_i (J(q)^T F)_i (virtual work:
dq_i = d_i dx_i), which each board's physics integrates together with its own springs, friction
and motors. Joint stiffness is the same in both frames (d_i^2 = 1). The links are massless apart
from what ``QbmovePhysicsParams.shaft_inertia`` puts on each shaft (the arm sets it to
``link_inertia``, the inertia of the link and the next qbmove about the joint, lumped per
joint).

The coupled step `SimulatedArm.step` is deterministic and needs no thread: it computes the EE
position and velocity from the true shaft states, the contact force (a constant applied force plus
the perturbing robot's spring-damper contact, vsa_ros/sim/perturber.py), sets each board's external
torque and steps every board by dt. The force is held over the step (explicit in the coupling,
semi-implicit inside each board). That is stable while omega * dt < 2 for the stiffest contact
mode, omega^2 = k_contact * sigma_max(J)^2 / link_inertia: with the defaults (1e4 N/m, 0.01 kg*m^2,
sigma_max(J)^2 <= 0.3 m^2 for 4 x 0.1 m) omega * dt <= 0.55 at dt = 1 ms.

Truth for verification: `true_joint_stiffness` reads each board's spring state (eq. 5 at the true
shaft and motor angles) and `true_cartesian_stiffness` is eq. 10 at the true joint angles with
those stiffnesses, K_c = (J K_j^-1 J^T)^-1. Under load the chain's tangent stiffness also has a
geometric term proportional to the force, which eq. 10 (and the article) leaves out; it vanishes
at the unloaded equilibrium, the point the perturbation experiment estimates K_c at.

Threads: when the boards are also served on ptys (vsa_ros/nodes/vsa_sim_node.py) they are
stepped only here (board.step runs the firmware's 1 kHz cycle and the physics), under ``locks``
(the pty ports' locks, taken in order), so the serial side always sees a consistent state.
"""

from __future__ import annotations

from collections.abc import Sequence
import contextlib
import dataclasses
import math
from typing import Any, Callable, Iterator, Protocol

import numpy as np
import numpy.typing as npt

from vsa_ros.core.kinematics import PlanarArm
from vsa_ros.core.qbmove_model import QbmoveModel, SpringParameters
from vsa_ros.sim.perturber import Perturber
from vsa_ros.sim.qbmove_board import BoardConfig, CYCLE_TIME, QbmoveBoard
from vsa_ros.sim.qbmove_physics import QbmovePhysics, QbmovePhysicsParams

__all__ = ['CoupledBoard', 'DEFAULT_LINK_INERTIA', 'PerturbationRecord', 'SimulatedArm',
           'asymmetric_springs', 'joint_direction', 'motor_positions_for']


class _Steppable(Protocol):
    def step(self, dt: float) -> Any: ...


FloatArray = npt.NDArray[np.float64]

#: Inertia lumped on each joint [kg*m^2]: a 0.1 m link carrying the next qbmove (0.6 kg cube,
#: qbmove-protocol.md §7) has 0.006 kg*m^2 about the joint; rounded up for margin.
DEFAULT_LINK_INERTIA = 0.01
#: Default integration step [s], the boards' 1 kHz.
DEFAULT_DT = 1.0e-3


def asymmetric_springs(asymmetry: float) -> tuple[SpringParameters, SpringParameters]:
    """
    Return nominal springs (method.md eq. 5) made asymmetric: k (1 + asymmetry), k (1 - asymmetry).

    Parameters
    ----------
    asymmetry : float
        Relative difference of the two springs' torque scales, in (-1, 1).

    """
    if not (math.isfinite(asymmetry) and -1.0 < asymmetry < 1.0):
        raise ValueError(f'asymmetry must be in (-1, 1), got {asymmetry!r}')
    nominal = SpringParameters()
    return nominal.scaled(k_factor=1.0 + asymmetry), nominal.scaled(k_factor=1.0 - asymmetry)


def joint_direction(board: object) -> int:
    """
    Return the sign d that maps a board's internal shaft angle x to its host-frame angle d x.

    -1 for a board whose firmware has the FW-ADV sign quirk on (``config.sign_quirk``,
    qbmove-protocol.md §3.5), +1 for any other board and for a bare `QbmovePhysics`.

    Parameters
    ----------
    board : QbmoveBoard or QbmovePhysics
        The joint's board.

    """
    config = getattr(board, 'config', None)
    return -1 if getattr(config, 'sign_quirk', False) else 1


def motor_positions_for(springs: tuple[SpringParameters, SpringParameters], position: float,
                        stiffness: float) -> tuple[float, float]:
    """
    Return motor angles that hold a shaft at ``position`` with joint ``stiffness``, unloaded.

    Uses the analytic inverse of the antagonistic model (method.md eq. 4-5) with the board's
    true springs, so asymmetric boards are placed exactly.

    Parameters
    ----------
    springs : tuple of 2 SpringParameters
        The board's springs (motor 1, motor 2).
    position : float
        Shaft angle [rad].
    stiffness : float
        Joint stiffness [N*m/rad] (clamped into what the springs can give).

    Returns
    -------
    tuple of 2 float
        (q1, q2) [rad].

    """
    model = QbmoveModel(*springs)
    result = model.inverse(position, stiffness)
    return float(result.q1), float(result.q2)


class CoupledBoard(QbmoveBoard):
    """
    A simulated qbmove board that runs a hook at the start of each 1 ms firmware cycle.

    The hook lets `SimulatedArm` update the shaft loads at the boards' own rate when a pty bus
    steps the boards in its physics thread (`SimulatedArm.attach_to_board_cycles`).

    Parameters
    ----------
    config : BoardConfig, optional
        As for `QbmoveBoard`.

    """

    def __init__(self, config: BoardConfig | None = None) -> None:
        super().__init__(config)
        self.cycle_hook: Callable[[], None] | None = None

    def cycle(self) -> None:
        """Run the hook (if any), then one firmware cycle and the physics."""
        hook = self.cycle_hook
        if hook is not None:
            hook()
        super().cycle()


@dataclasses.dataclass(frozen=True)
class PerturbationRecord:
    """
    Samples of one perturbation run (`SimulatedArm.record_perturbation`).

    Attributes
    ----------
    times : ndarray, shape (N,)
        Time since the perturbation started [s].
    positions : ndarray, shape (N, 2)
        EE positions [m].
    forces : ndarray, shape (N, 2)
        F/T readings of the force applied to the EE (noise and bias included) [N].
    true_forces : ndarray, shape (N, 2)
        True contact forces [N].
    targets : ndarray, shape (N, 2)
        Perturber targets [m].
    true_stiffness : ndarray, shape (N, 2, 2)
        True K_c (eq. 10 at the true spring states) at each sample [N/m].
    true_stiffness_start : ndarray, shape (2, 2)
        True K_c at the unloaded start [N/m].

    """

    times: FloatArray
    positions: FloatArray
    forces: FloatArray
    true_forces: FloatArray
    targets: FloatArray
    true_stiffness: FloatArray
    true_stiffness_start: FloatArray


class SimulatedArm:
    """
    Planar arm whose joints are the shafts of simulated qbmoves.

    Parameters
    ----------
    boards : sequence of QbmoveBoard or QbmovePhysics
        One board per joint, base first: anything with ``step(dt)`` whose physics is itself or
        its ``physics`` attribute.
    link_lengths : sequence of float, optional
        Link lengths [m]; default 0.1 m per joint (the article's arm).
    perturber : Perturber, optional
        The perturbing robot; its contact acts only while `perturbing` is true.
    locks : sequence of locks, optional
        Held (in order) while stepping and reading the boards (shared with the serial side).
    directions : sequence of int, optional
        Per joint, +1 or -1: the joint angle is direction * the board's internal shaft angle.
        Default: `joint_direction` of each board (-1 with the FW-ADV sign quirk, else +1).

    Attributes
    ----------
    directions : ndarray of float, shape (n_joints,)
        The joints' directions (+1.0 or -1.0).

    """

    def __init__(self, boards: Sequence[_Steppable],
                 link_lengths: Sequence[float] | None = None,
                 perturber: Perturber | None = None,
                 locks: Sequence[Any] = (),
                 directions: Sequence[int] | None = None) -> None:
        if len(boards) < 1:
            raise ValueError('boards must hold at least one QbmoveBoard or QbmovePhysics')
        self.boards = list(boards)
        self.physics: list[QbmovePhysics] = [getattr(b, 'physics', b) for b in self.boards]
        for physics in self.physics:
            if not isinstance(physics, QbmovePhysics):
                raise TypeError(f'boards must be QbmoveBoard or QbmovePhysics, got {physics!r}')
        lengths = [0.1] * len(self.boards) if link_lengths is None else list(link_lengths)
        if len(lengths) != len(self.boards):
            raise ValueError(f'link_lengths must have one length per board ({len(self.boards)}),'
                             f' got {len(lengths)}')
        if directions is None:
            signs = [joint_direction(b) for b in self.boards]
        else:
            signs = list(directions)
            if len(signs) != len(self.boards) or any(d not in (1, -1) for d in signs):
                raise ValueError(f'directions must be {len(self.boards)} values of +1 or -1, '
                                 f'got {signs}')
        self.directions = np.array(signs, dtype=float)
        # Python floats for the 1 kHz load update.
        self._signs = [float(d) for d in signs]
        self.kinematics = PlanarArm(lengths)
        self.perturber = perturber
        self.locks = list(locks)
        self.time = 0.0
        self.applied_force = np.zeros(2)
        self.contact_force = np.zeros(2)
        self.total_force = np.zeros(2)
        self._attached = False
        self._perturbing = False
        self._perturb_start = 0.0

    @classmethod
    def create(cls, n_joints: int = 4, link_length: float = 0.1,
               joint_positions: Sequence[float] | None = None,
               joint_stiffness: Sequence[float] | float = 5.0,
               asymmetry: Sequence[float] | float = 0.0,
               link_inertia: float = DEFAULT_LINK_INERTIA,
               perturber: Perturber | None = None,
               seed: int | None = 0, **physics: float) -> SimulatedArm:
        """
        Build an arm of identical links with boards placed at a configuration, at rest.

        Parameters
        ----------
        n_joints : int
            Number of joints (and boards).
        link_length : float
            Length of every link [m].
        joint_positions : sequence of float, optional
            Shaft angles [rad]; default 0.3 rad each (away from the stretched singularity).
        joint_stiffness : float or sequence of float
            Joint stiffness of each board at that configuration [N*m/rad].
        asymmetry : float or sequence of float
            Per board, relative difference of the springs' k: spring 1 gets k (1 + asymmetry),
            spring 2 k (1 - asymmetry) (method.md: real actuators are not symmetric).
        link_inertia : float
            Inertia lumped on each shaft [kg*m^2].
        perturber : Perturber, optional
            The perturbing robot.
        seed : int or None
            Seed of the boards' current noise (board i gets seed + i).
        **physics
            Other `QbmovePhysicsParams` fields (shaft_damping, shaft_coulomb, ...).

        """
        if n_joints < 1:
            raise ValueError(f'n_joints must be >= 1, got {n_joints}')
        q = [0.3] * n_joints if joint_positions is None else [float(v) for v in joint_positions]
        k = np.broadcast_to(np.asarray(joint_stiffness, dtype=float), (n_joints,))
        asym = np.broadcast_to(np.asarray(asymmetry, dtype=float), (n_joints,))
        if len(q) != n_joints:
            raise ValueError(f'joint_positions must have {n_joints} values, got {len(q)}')
        if np.any(np.abs(asym) >= 1.0):
            raise ValueError(f'asymmetry must be in (-1, 1), got {asym}')
        boards = []
        for i in range(n_joints):
            params = QbmovePhysicsParams(springs=asymmetric_springs(float(asym[i])),
                                         shaft_inertia=link_inertia, **physics)
            board = QbmovePhysics(params, seed=None if seed is None else seed + i)
            board.motors_enabled = True
            boards.append(board)
        arm = cls(boards, [link_length] * n_joints, perturber=perturber)
        arm.place(q, k)
        return arm

    def place(self, joint_positions: Sequence[float] | npt.ArrayLike,
              joint_stiffness: Sequence[float] | npt.ArrayLike | float) -> None:
        """
        Put the motors where they hold the given configuration unloaded, shafts at rest there.

        Motor angles come from the inverse antagonistic model with each board's true springs
        (`motor_positions_for`) at the internal shaft angle direction * q; the motor references
        follow, so enabled servos hold them (a board's firmware overrides them with its own
        references at its next cycle once its motors are on).

        Parameters
        ----------
        joint_positions : array_like, shape (n_joints,)
            Joint angles q in the host's frame [rad].
        joint_stiffness : float or array_like, shape (n_joints,)
            Joint stiffnesses [N*m/rad].

        """
        q = np.asarray(joint_positions, dtype=float)
        if q.shape != (self.n_joints,) or not np.all(np.isfinite(q)):
            raise ValueError(f'joint_positions must be {self.n_joints} finite angles [rad]')
        k = np.broadcast_to(np.asarray(joint_stiffness, dtype=float), (self.n_joints,))
        if not np.all(np.isfinite(k)) or not np.all(k > 0.0):
            raise ValueError('joint_stiffness must be finite and > 0 [N*m/rad]')
        with self.locked():
            for physics, sign, position, stiffness in zip(self.physics, self._signs, q, k):
                shaft = sign * float(position)
                q1, q2 = motor_positions_for(physics.params.springs, shaft, float(stiffness))
                physics.set_motor_positions(q1, q2)
                physics.set_shaft_state(shaft, 0.0)

    # -- state ------------------------------------------------------------------------------

    @contextlib.contextmanager
    def locked(self) -> Iterator[None]:
        """Hold every lock in ``locks`` (in order) for a consistent view of the boards."""
        with contextlib.ExitStack() as stack:
            for lock in self.locks:
                stack.enter_context(lock)
            yield

    @property
    def n_joints(self) -> int:
        """Return the number of joints."""
        return len(self.boards)

    @property
    def joint_positions(self) -> FloatArray:
        """Return the true joint angles, direction * shaft angle [rad], shape (n_joints,)."""
        return self.directions * np.array([p.shaft_position for p in self.physics])

    @property
    def joint_velocities(self) -> FloatArray:
        """Return the true joint speeds, direction * shaft speed [rad/s], shape (n_joints,)."""
        return self.directions * np.array([p.shaft_velocity for p in self.physics])

    def true_joint_stiffness(self) -> FloatArray:
        """Return each board's true spring stiffness (eq. 5) [N*m/rad], shape (n_joints,)."""
        with self.locked():
            return np.array([p.stiffness for p in self.physics])

    def ee_position(self) -> FloatArray:
        """Return the true EE position (eq. 7-8) [m], shape (2,)."""
        with self.locked():
            return self.kinematics.fk(self.joint_positions)

    def ee_orientation(self) -> float:
        """Return the true EE orientation (eq. 9) [rad]."""
        with self.locked():
            return self.kinematics.orientation(self.joint_positions)

    def ee_velocity(self) -> FloatArray:
        """Return the true EE velocity J(x) x' [m/s], shape (2,)."""
        with self.locked():
            return self.kinematics.jacobian(self.joint_positions) @ self.joint_velocities

    def true_cartesian_stiffness(self) -> FloatArray:
        """
        Return eq. 10 at the true joint angles and the boards' true joint stiffnesses.

        Returns
        -------
        ndarray, shape (2, 2)
            K_c [N/m].

        """
        with self.locked():
            q = self.joint_positions
            k = np.array([p.stiffness for p in self.physics])
        return self.kinematics.cartesian_stiffness(q, k)

    # -- perturbation -----------------------------------------------------------------------

    @property
    def perturbing(self) -> bool:
        """Whether the perturber's contact acts on the EE."""
        return self._perturbing

    def start_perturbation(self) -> None:
        """Bring the perturber into contact; its motion time starts now (``self.time``)."""
        if self.perturber is None:
            raise ValueError('start_perturbation needs a perturber')
        self._perturb_start = self.time
        self._perturbing = True

    def stop_perturbation(self) -> None:
        """Withdraw the perturber (no contact force from the next step on)."""
        self._perturbing = False

    @property
    def perturbation_time(self) -> float:
        """Time since the perturbation started [s] (meaningful while perturbing)."""
        return self.time - self._perturb_start

    # -- dynamics ---------------------------------------------------------------------------

    def update_loads(self) -> FloatArray:
        """
        Set every shaft's external torque d_i (J(q)^T F)_i from the present state (no time step).

        F is the applied force plus, while perturbing, the perturber's contact force at
        ``self.time``. Called at the start of each step (by `step`, or by the first joint's
        `CoupledBoard` when a pty bus steps the boards).

        Returns
        -------
        ndarray, shape (2,)
            Total force applied to the EE [N].

        """
        q = self.joint_positions
        jac = self.kinematics.jacobian(q)
        force = self.applied_force.copy()
        if self._perturbing and self.perturber is not None:
            ee = self.kinematics.fk(q)
            ee_velocity = jac @ self.joint_velocities
            self.contact_force = self.perturber.contact_force(
                self.time - self._perturb_start, ee, ee_velocity)
            force += self.contact_force
        else:
            self.contact_force = np.zeros(2)
        # Statics of the serial chain: tau_q = J^T F on the joint angles q = d x, so the shaft
        # (internal frame x) gets d tau_q (virtual work tau_q dq = d tau_q dx).
        torques = jac.T @ force
        for physics, sign, torque in zip(self.physics, self._signs, torques):
            physics.external_torque = sign * float(torque)
        self.total_force = force
        return force

    def step(self, dt: float = DEFAULT_DT) -> FloatArray:
        """
        Advance the coupled arm and boards by dt.

        Boards (`QbmoveBoard`) run one firmware cycle per whole millisecond, so dt should be a
        multiple of 1 ms for them; bare physics take any dt.

        Parameters
        ----------
        dt : float
            Time step [s], > 0 (1 ms is the boards' rate).

        Returns
        -------
        ndarray, shape (2,)
            Total force applied to the EE over this step [N] (applied force plus contact).

        Raises
        ------
        RuntimeError
            When the arm is attached to its boards' cycles (`attach_to_board_cycles`): then
            whoever steps the boards steps the arm.

        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        if self._attached:
            raise RuntimeError("the arm is attached to its boards' cycles: step the boards")
        with self.locked():
            force = self.update_loads()
            for board in self.boards:
                board.step(dt)
            self.time += dt
        return force

    def attach_to_board_cycles(self) -> None:
        """
        Let the boards drive the arm: the first joint's board updates the loads every cycle.

        For boards stepped elsewhere (a `PtyBus` physics thread steps every board at 1 kHz):
        joint 0 must be a `CoupledBoard`; at the start of each of its 1 ms cycles the arm
        updates every shaft's load (`update_loads`) and advances its time by 1 ms. The bus
        holds each port's lock while it cycles that port's boards.

        """
        first = self.boards[0]
        if not isinstance(first, CoupledBoard):
            raise TypeError('attach_to_board_cycles needs a CoupledBoard as joint 0')
        first.cycle_hook = self._on_board_cycle
        self._attached = True

    def detach_from_board_cycles(self) -> None:
        """Undo `attach_to_board_cycles`."""
        first = self.boards[0]
        if isinstance(first, CoupledBoard):
            first.cycle_hook = None
        self._attached = False

    def _on_board_cycle(self) -> None:
        self.update_loads()
        self.time += CYCLE_TIME

    def run(self, duration: float, dt: float = DEFAULT_DT) -> None:
        """
        Step the arm for ``duration`` seconds.

        Parameters
        ----------
        duration : float
            Simulated time [s], >= 0.
        dt : float
            Step [s].

        """
        for _ in range(int(round(duration / dt))):
            self.step(dt)

    def record_perturbation(self, duration: float, sample_period: float = 0.005,
                            dt: float = DEFAULT_DT) -> PerturbationRecord:
        """
        Run the perturbation experiment for ``duration`` and record the F/T samples.

        Starts the perturbation (the perturber must be set) unless it already runs, steps the
        arm and samples the perturber's sensor every ``sample_period``.

        Parameters
        ----------
        duration : float
            Simulated time [s].
        sample_period : float
            Time between samples [s] (0.005 s: 200 Hz).
        dt : float
            Integration step [s].

        Returns
        -------
        PerturbationRecord
            The samples and the true K_c at the start.

        """
        if self.perturber is None:
            raise ValueError('record_perturbation needs a perturber')
        true_start = self.true_cartesian_stiffness()
        if not self.perturbing:
            self.start_perturbation()
        every = max(1, int(round(sample_period / dt)))
        samples = []
        true_stiffness = []
        for i in range(int(round(duration / dt))):
            self.step(dt)
            if i % every == every - 1:
                samples.append(self.perturber.sample(
                    self.perturbation_time, self.ee_position(), self.ee_orientation(),
                    self.contact_force))
                true_stiffness.append(self.true_cartesian_stiffness())
        return PerturbationRecord(
            times=np.array([s.time for s in samples]),
            positions=np.array([s.ee_position for s in samples]),
            forces=np.array([s.measured_force[:2] for s in samples]),
            true_forces=np.array([s.force for s in samples]),
            targets=np.array([s.target for s in samples]),
            true_stiffness=np.array(true_stiffness),
            true_stiffness_start=true_start)

    def physics_params(self) -> list[QbmovePhysicsParams]:
        """Return a copy of every board's physical parameters."""
        return [dataclasses.replace(p.params) for p in self.physics]
