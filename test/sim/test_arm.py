"""Tests of the simulated VSA arm: statics through J^T F, true K_c, coupling with real boards."""

import math
import struct
import zlib

import matplotlib.image
import numpy as np
import pytest
from scipy import optimize

from vsa_ros.core import qbmove_protocol as qp
from vsa_ros.core.estimation import estimate_stiffness, orientation_error, relative_error
from vsa_ros.core.kinematics import PlanarArm
from vsa_ros.sim.arm import asymmetric_springs, joint_direction, SimulatedArm
from vsa_ros.sim.perturber import ContactModel, ForceTorqueSensor, Perturber, RandomPerturbation
from vsa_ros.sim.qbmove_board import BoardConfig, QbmoveBoard
from vsa_ros.sim.qbmove_physics import QbmovePhysicsParams
from vsa_ros.tools.demo import figures

# The article's initial configuration of case T2-4 (method.md, Table 2) [rad].
Q_T24 = np.array([0.3224, 0.0336, 0.3768, 1.3664])
A_SPRING, K_SPRING = 6.8465, 0.0223  # method.md eq. 5
RAD_PER_WIRE_TICK = math.pi / 16384  # qbmove-protocol.md §3.1, res = 1


def fk(q, lengths):
    """Eq. 7-8, written out here so the test does not rely on the code under test."""
    phi = np.cumsum(q)
    return np.array([np.sum(lengths * np.cos(phi)), np.sum(lengths * np.sin(phi))])


def jacobian_fd(q, lengths, h=1e-7):
    """Central-difference Jacobian of eq. 7-8."""
    columns = []
    for i in range(len(q)):
        dq = np.zeros(len(q))
        dq[i] = h
        columns.append((fk(q + dq, lengths) - fk(q - dq, lengths)) / (2 * h))
    return np.array(columns).T


def eq5_stiffness(shaft, motors, springs):
    """Eq. 5 per spring, sum of a k cosh(a (x - q_i))."""
    return sum(s.a * s.k * math.cosh(s.a * (shaft - m)) for s, m in zip(springs, motors))


def test_placed_configuration_has_requested_joint_stiffness():
    arm = SimulatedArm.create(joint_positions=Q_T24, joint_stiffness=[4.0, 6.0, 8.0, 12.0])
    np.testing.assert_allclose(arm.joint_positions, Q_T24)
    # Symmetric springs: q1 = x + p, q2 = x - p with 2 a k cosh(a p) = S (method.md eq. 4-5).
    for physics, stiffness in zip(arm.physics, [4.0, 6.0, 8.0, 12.0]):
        preset = math.acosh(stiffness / (2 * A_SPRING * K_SPRING)) / A_SPRING
        q1, q2 = physics.motor_positions
        assert (q1 - q2) / 2 == pytest.approx(preset, abs=1e-9)
    np.testing.assert_allclose(arm.true_joint_stiffness(), [4.0, 6.0, 8.0, 12.0], rtol=1e-9)
    # Unloaded, the arm stays where it was placed.
    arm.run(0.5)
    np.testing.assert_allclose(arm.joint_positions, Q_T24, atol=1e-9)


def static_equilibrium(arm, force, lengths):
    """Solve sum of spring torques = (J(q)^T F)_i for q with scipy (nonlinear statics)."""
    motors = [p.motor_positions for p in arm.physics]
    springs = [p.params.springs for p in arm.physics]

    def residual(q):
        tau_ext = jacobian_fd(q, lengths).T @ force
        tau_springs = [sum(s.k * math.sinh(s.a * (qi - m)) for s, m in zip(sp, mo))
                       for qi, sp, mo in zip(q, springs, motors)]
        return np.array(tau_springs) - tau_ext

    return optimize.fsolve(residual, arm.joint_positions, xtol=1e-13)


def test_applied_force_gives_compliance_times_force():
    # No shaft friction here: stiction would hold the shafts short of the static equilibrium.
    stiffness = np.array([6.0, 5.0, 8.0, 10.0])
    arm = SimulatedArm.create(joint_positions=Q_T24, joint_stiffness=stiffness,
                              shaft_coulomb=0.0, shaft_damping=0.2)
    lengths = np.full(4, 0.1)
    ee0 = arm.ee_position()
    np.testing.assert_allclose(ee0, fk(Q_T24, lengths), atol=1e-12)
    jac = jacobian_fd(Q_T24, lengths)
    compliance = jac @ np.diag(1.0 / stiffness) @ jac.T  # eq. 10 inverted
    for force in (np.array([0.4, 0.0]), np.array([0.0, -0.4]), np.array([0.3, 0.3])):
        arm.place(Q_T24, stiffness)
        arm.applied_force = force
        arm.run(3.0)
        assert np.linalg.norm(arm.joint_velocities) < 1e-4  # settled
        # Exactly the nonlinear static equilibrium of springs against J^T F ...
        np.testing.assert_allclose(arm.joint_positions, static_equilibrium(arm, force, lengths),
                                   atol=2e-6)
        # ... which to first order is dX = K_c^-1 F (eq. 10). The springs stiffen as cosh(a d)
        # and J turns with q (a geometric stiffness of about |F| * 0.3 m against 5-10 N*m/rad):
        # second-order effects of up to 5 % at these 0.4 N loads.
        deflection = arm.ee_position() - ee0
        expected = compliance @ force
        np.testing.assert_allclose(deflection, expected, atol=0.05 * np.linalg.norm(expected))
        # Joint statics: every shaft's springs balance its share J^T F.
        torques = [p.external_torque for p in arm.physics]
        np.testing.assert_allclose(torques, jacobian_fd(arm.joint_positions, lengths).T @ force,
                                   atol=1e-6)
        np.testing.assert_allclose([p.elastic_torque for p in arm.physics], -np.array(torques),
                                   atol=1e-4)


def test_true_cartesian_stiffness_is_eq10_at_the_true_spring_states():
    arm = SimulatedArm.create(joint_positions=Q_T24, joint_stiffness=[5.0, 9.0, 7.0, 11.0],
                              asymmetry=[0.1, -0.15, 0.0, 0.2])
    arm.applied_force = np.array([0.8, -1.2])  # load it so the springs leave their presets
    arm.run(1.0)
    q = arm.joint_positions
    assert np.max(np.abs(q - Q_T24)) > 0.01
    k_true = np.array([eq5_stiffness(p.shaft_position, p.motor_positions, p.params.springs)
                       for p in arm.physics])
    assert np.max(np.abs(k_true - [5.0, 9.0, 7.0, 11.0])) > 0.1
    np.testing.assert_allclose(arm.true_joint_stiffness(), k_true, rtol=1e-12)
    jac = jacobian_fd(q, np.full(4, 0.1))
    expected = np.linalg.inv(jac @ np.diag(1.0 / k_true) @ jac.T)
    np.testing.assert_allclose(arm.true_cartesian_stiffness(), expected, rtol=1e-6)
    # And the chain's kinematics agrees with PlanarArm's eq. 10.
    np.testing.assert_allclose(arm.true_cartesian_stiffness(),
                               arm.kinematics.cartesian_stiffness(q, k_true), rtol=1e-12)


def test_asymmetric_boards_are_placed_exactly():
    springs = asymmetric_springs(0.2)
    assert springs[0].k == pytest.approx(0.0223 * 1.2) and springs[1].k == pytest.approx(
        0.0223 * 0.8)
    arm = SimulatedArm.create(joint_positions=Q_T24, joint_stiffness=8.0, asymmetry=0.2)
    for physics, position in zip(arm.physics, Q_T24):
        # Unloaded balance of the two different springs, and the requested eq. 5 stiffness.
        q1, q2 = physics.motor_positions
        tau = [s.k * math.sinh(s.a * (position - m)) for s, m in zip(springs, (q1, q2))]
        assert sum(tau) == pytest.approx(0.0, abs=1e-9)
        assert eq5_stiffness(position, (q1, q2), springs) == pytest.approx(8.0, rel=1e-9)
    arm.run(0.3)
    np.testing.assert_allclose(arm.joint_positions, Q_T24, atol=1e-6)


def test_arm_steps_real_boards_and_their_encoders_see_the_load():
    params = QbmovePhysicsParams(shaft_inertia=0.01)
    boards = [QbmoveBoard(BoardConfig(device_id=i + 1, physics=params)) for i in range(4)]
    arm = SimulatedArm(boards)
    arm.place(Q_T24, 6.0)
    arm.applied_force = np.array([0.0, 0.5])
    arm.run(1.0)
    # One firmware cycle per millisecond on every board.
    assert all(b.time == pytest.approx(1.0) for b in boards)
    deflection = arm.joint_positions - Q_T24
    assert np.max(np.abs(deflection)) > 0.005
    # The firmware's shaft encoder (internal ticks, 16-tick quantum) follows the loaded shaft.
    for board, physics in zip(boards, arm.physics):
        ticks = board.internal_positions()[2]
        assert abs(ticks * 2 * math.pi / 65536 - physics.shaft_position) < 32 * 2 * math.pi / 65536


def test_perturbation_is_stable_and_follows_the_target():
    arm = SimulatedArm.create(joint_positions=Q_T24, joint_stiffness=12.0)
    centre = arm.ee_position()
    motion = RandomPerturbation(centre, amplitude=0.015, seed=4)
    arm.perturber = Perturber(motion, ContactModel(1.0e4, 10.0), ForceTorqueSensor(seed=5))
    arm.start_perturbation()
    gaps = []
    for _ in range(3000):
        force = arm.step(1e-3)
        target, _ = motion.target(arm.perturbation_time)
        gaps.append(np.linalg.norm(arm.ee_position() - target))
        assert np.all(np.isfinite(force))
    # The EE lags the stiff contact by F / k_contact: a few N over 1e4 N/m, below 1 mm.
    assert max(gaps) < 1e-3
    offsets = arm.ee_position() - centre
    assert np.all(np.abs(offsets) <= 0.015 + 1e-3)
    arm.stop_perturbation()
    arm.step(1e-3)
    np.testing.assert_array_equal(arm.contact_force, 0.0)


def test_perturbation_estimate_matches_true_stiffness():
    # The verification experiment without ROS: random XY perturbations of 1 cm around the
    # equilibrium (quasi-static), F/T noise 0.05 N and bias, eq. 18 with a fitted offset.
    arm = SimulatedArm.create(joint_positions=Q_T24, joint_stiffness=12.0)
    k_true = arm.true_cartesian_stiffness()
    motion = RandomPerturbation(arm.ee_position(), amplitude=0.01, seed=0)
    sensor = ForceTorqueSensor(force_noise_std=0.05, seed=10)
    arm.perturber = Perturber(motion, ContactModel(1.0e4, 10.0), sensor)
    arm.start_perturbation()
    positions, forces = [], []
    for i in range(6000):
        arm.step(1e-3)
        if i % 5 == 0:
            sample = arm.perturber.sample(arm.perturbation_time, arm.ee_position(), 0.0,
                                          arm.contact_force)
            positions.append(sample.ee_position)
            forces.append(sample.measured_force[:2])
    estimate = estimate_stiffness(np.array(positions), np.array(forces))
    assert relative_error(k_true, estimate.matrix) < 0.05
    assert orientation_error(k_true, estimate.matrix) < 2.0
    # The fitted offset absorbs the sensor bias (equilibrium = centre of the motion).


def test_same_seed_same_run():
    def run():
        arm = SimulatedArm.create(joint_positions=Q_T24, joint_stiffness=7.0, seed=3)
        arm.perturber = Perturber(RandomPerturbation(arm.ee_position(), seed=2),
                                  sensor=ForceTorqueSensor(seed=1))
        arm.start_perturbation()
        arm.run(0.5)
        return arm.joint_positions
    np.testing.assert_array_equal(run(), run())


def read_png_header(path):
    """Return (width, height) from a PNG's IHDR after checking signature, CRC and IEND."""
    data = open(path, 'rb').read()
    assert data[:8] == b'\x89PNG\r\n\x1a\n'
    length, kind = struct.unpack('>I4s', data[8:16])
    assert kind == b'IHDR' and length == 13
    (crc,) = struct.unpack('>I', data[16 + length:20 + length])
    assert zlib.crc32(data[12:16 + length]) == crc
    assert data[-12:] == b'\x00\x00\x00\x00IEND\xaeB`\x82'
    return struct.unpack('>II', data[16:24])


def test_fig10_forces_png_from_a_perturbation_run(tmp_path):
    arm = SimulatedArm.create(joint_positions=Q_T24, joint_stiffness=12.0)
    motion = RandomPerturbation(arm.ee_position(), amplitude=0.01, seed=0)
    arm.perturber = Perturber(motion, ContactModel(), ForceTorqueSensor(seed=1))
    record = arm.record_perturbation(2.0)
    assert record.positions.shape == (400, 2) and record.forces.shape == (400, 2)
    np.testing.assert_allclose(np.diff(record.times), 0.005, atol=1e-9)
    estimate = estimate_stiffness(record.positions, record.forces)
    path = figures.plot_forces(tmp_path / 'fig' / 'forces.png', record.times, record.forces,
                               estimate.predict_forces(record.positions), title='Fig. 10')
    # 8 x 5.5 in at 110 dpi.
    assert read_png_header(path) == (880, 605)
    image = matplotlib.image.imread(path)
    assert image.shape[:2] == (605, 880)
    assert image[..., :3].std() > 0.05  # something is drawn, not a blank canvas
    panel = {'title': 'T2-4', 'points': PlanarArm([0.1] * 4).joint_positions(Q_T24),
             'matrices': {'true': record.true_stiffness_start, 'estimated': estimate.matrix}}
    path = figures.plot_arm_ellipses(tmp_path / 'ellipses.png', [panel])
    assert read_png_header(path) == (660, 660)  # one 6 x 6 in panel at 110 dpi
    with pytest.raises(ValueError, match='re_estimated'):
        figures.plot_forces(tmp_path / 'x.png', record.times, record.forces, record.forces[:-1])
    assert not (tmp_path / 'x.png').exists()


def _wire_shaft_angles(boards):
    """Shaft angles as the host reads them: GET_MEASUREMENTS over each board's protocol [rad]."""
    angles = []
    for board in boards:
        reply = board.receive(qp.encode_get_measurements(board.device_id))
        angles.append(qp.decode_measurements(qp.parse_frame(reply)).shaft * RAD_PER_WIRE_TICK)
    return np.array(angles)


@pytest.mark.parametrize('flavor, direction', [('ADV', -1), ('MMP', 1)])
def test_joint_angles_are_the_host_frame_angles_commanded_over_the_wire(flavor, direction):
    # A host commands every board through the protocol (SET_INPUTS in wire ticks, §3.1) to hold
    # its shaft at q with a preset p: motor 1 at q + p, motor 2 at q - p in the host's frame.
    # FW-ADV boards store the references negated (§3.5), so internally their shafts sit at -q;
    # the arm must still be where eq. 7-8 of the host-frame angles puts it, not its mirror.
    # Damped well (zeta about 0.6) so the shafts settle within the run.
    params = QbmovePhysicsParams(shaft_inertia=0.01, shaft_coulomb=0.0, shaft_damping=0.2)
    boards = [QbmoveBoard(BoardConfig(device_id=i + 1, flavor=flavor, physics=params))
              for i in range(4)]
    assert [joint_direction(b) for b in boards] == [direction] * 4
    arm = SimulatedArm(boards)
    np.testing.assert_array_equal(arm.directions, direction)
    preset = 0.4
    for board, q in zip(boards, Q_T24):
        # ACTIVATE first: it resets the references to the present positions.
        board.receive(qp.encode_activate(board.device_id, True))
        board.receive(qp.encode_set_inputs(board.device_id,
                                           round((q + preset) / RAD_PER_WIRE_TICK),
                                           round((q - preset) / RAD_PER_WIRE_TICK)))
    arm.run(2.0)
    lengths = np.full(4, 0.1)
    measured = _wire_shaft_angles(boards)
    # The encoders' 16-tick quantum (8 wire ticks, 1.5e-3 rad) bounds every angle's error.
    np.testing.assert_allclose(measured, Q_T24, atol=3e-3)
    np.testing.assert_allclose(arm.joint_positions, measured, atol=1.6e-3)
    # The internal frame is the host's mirrored on ADV, the same on MMP.
    np.testing.assert_allclose([p.shaft_position for p in arm.physics], direction * measured,
                               atol=1.6e-3)
    # The end effector is where eq. 7-8 of the host-frame angles says (y = +0.22 m, not -0.22).
    assert fk(Q_T24, lengths)[1] > 0.2
    np.testing.assert_allclose(arm.ee_position(), fk(measured, lengths), atol=1.5e-3)
    np.testing.assert_allclose(arm.ee_position(), PlanarArm(lengths).fk(Q_T24), atol=3e-3)
    # True K_c: eq. 10 with J at the host-frame angles and the springs' eq. 5 stiffness (the
    # same in both frames). k12 has the host frame's sign, not the mirror's.
    k_true = np.array([eq5_stiffness(p.shaft_position, p.motor_positions, p.params.springs)
                       for p in arm.physics])
    np.testing.assert_allclose(k_true, 2 * A_SPRING * K_SPRING * math.cosh(A_SPRING * preset),
                               rtol=0.05)
    jac = jacobian_fd(arm.joint_positions, lengths)
    expected = np.linalg.inv(jac @ np.diag(1.0 / k_true) @ jac.T)
    true_kc = arm.true_cartesian_stiffness()
    np.testing.assert_allclose(true_kc, expected, rtol=1e-6)
    commanded = PlanarArm(lengths).cartesian_stiffness(Q_T24, k_true)
    assert abs(commanded[0, 1]) > 0.1 * abs(commanded[0, 0])
    assert np.sign(true_kc[0, 1]) == np.sign(commanded[0, 1])
    np.testing.assert_allclose(true_kc, commanded, rtol=0.05, atol=0.05 * abs(commanded[0, 1]))


@pytest.mark.parametrize('flavor', ['ADV', 'MMP'])
def test_a_force_on_the_end_effector_deflects_it_along_the_compliance(flavor):
    # The load reaches each shaft as d (J^T F)_i: the EE gives way along K_c^-1 F (eq. 10) in
    # the host's frame on both firmwares, rather than against the force (a wrong sign would
    # make the contact push the arm away: an unstable perturbation experiment).
    params = QbmovePhysicsParams(shaft_inertia=0.01, shaft_coulomb=0.0, shaft_damping=0.2)
    boards = [QbmoveBoard(BoardConfig(device_id=i + 1, flavor=flavor, physics=params))
              for i in range(4)]
    arm = SimulatedArm(boards)
    for board, q in zip(boards, Q_T24):
        board.receive(qp.encode_activate(board.device_id, True))
        board.receive(qp.encode_set_inputs(board.device_id, round((q + 0.4) / RAD_PER_WIRE_TICK),
                                           round((q - 0.4) / RAD_PER_WIRE_TICK)))
    arm.run(2.0)
    lengths = np.full(4, 0.1)
    ee0 = fk(_wire_shaft_angles(boards), lengths)
    k_true = np.array([eq5_stiffness(p.shaft_position, p.motor_positions, p.params.springs)
                       for p in arm.physics])
    jac = jacobian_fd(arm.joint_positions, lengths)
    compliance = jac @ np.diag(1.0 / k_true) @ jac.T
    force = np.array([0.15, -0.1])
    arm.applied_force = force
    arm.run(2.0)
    # The host's own reading of the loaded arm (encoder quantum 1.5e-3 rad per joint).
    deflection = fk(_wire_shaft_angles(boards), lengths) - ee0
    expected = compliance @ force
    assert np.linalg.norm(expected) > 0.01
    assert float(deflection @ force) > 0.0
    np.testing.assert_allclose(deflection, expected, atol=0.15 * np.linalg.norm(expected))
    torques = np.array([p.external_torque for p in arm.physics])
    np.testing.assert_allclose(torques, arm.directions
                               * (jacobian_fd(arm.joint_positions, lengths).T @ force),
                               atol=1e-9)


def test_bare_physics_default_to_direction_plus_one_and_take_a_parameter():
    arm = SimulatedArm.create(joint_positions=Q_T24, joint_stiffness=6.0)
    np.testing.assert_array_equal(arm.directions, 1.0)
    mirrored = SimulatedArm(arm.physics, directions=[-1, 1, -1, 1])
    mirrored.place(Q_T24, 6.0)
    np.testing.assert_allclose(mirrored.joint_positions, Q_T24, atol=1e-12)
    np.testing.assert_allclose([p.shaft_position for p in mirrored.physics],
                               Q_T24 * [-1, 1, -1, 1], atol=1e-12)
    np.testing.assert_allclose(mirrored.ee_position(), fk(Q_T24, np.full(4, 0.1)), atol=1e-12)
    with pytest.raises(ValueError, match='directions'):
        SimulatedArm(arm.physics, directions=[1, 1, 0, 1])
    with pytest.raises(ValueError, match='directions'):
        SimulatedArm(arm.physics, directions=[1, 1])
