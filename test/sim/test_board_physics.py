"""Physics of the simulated qbmove against analytic spring formulas (method.md eq. 4-5)."""

import math
import time

import numpy as np
import pytest
from scipy import integrate, optimize

from vsa_ros.core import qbmove_protocol as qp
from vsa_ros.core.qbmove_model import SpringParameters
from vsa_ros.sim.qbmove_board import BoardConfig, QbmoveBoard
from vsa_ros.sim.qbmove_physics import (
    encoder_ticks, QbmovePhysics, QbmovePhysicsParams)

A, K = 6.8465, 0.0223


def settle(physics: QbmovePhysics, seconds: float = 2.0) -> None:
    for _ in range(int(seconds * 1000)):
        physics.step(0.001)


def test_symmetric_springs_equilibrium_at_mean_of_motors():
    physics = QbmovePhysics(motor_positions=(0.0, 0.0), seed=1)
    physics.motors_enabled = True
    physics.set_motor_references(0.5, 0.1)
    settle(physics)
    np.testing.assert_allclose(physics.motor_positions, [0.5, 0.1], atol=1e-9)
    # eq. 4: x_e = (q1 + q2) / 2, up to the band where Coulomb friction holds the shaft.
    stiffness = 2 * A * K * math.cosh(A * 0.2)
    assert abs(physics.shaft_position - 0.3) <= 0.01 / stiffness + 1e-6


def test_stiffness_formula_and_its_derivative_meaning():
    physics = QbmovePhysics(motor_positions=(0.4, -0.2), shaft_position=0.05)
    x, (q1, q2) = 0.05, (0.4, -0.2)
    expected = A * K * math.cosh(A * (x - q1)) + A * K * math.cosh(A * (x - q2))
    assert physics.stiffness == pytest.approx(expected, rel=1e-12)
    # S is minus the derivative of the elastic torque on the shaft.
    eps = 1e-6
    torque = []
    for dx in (-eps, eps):
        physics.set_shaft_state(x + dx)
        torque.append(physics.elastic_torque)
    assert -(torque[1] - torque[0]) / (2 * eps) == pytest.approx(expected, rel=1e-6)
    physics.set_shaft_state(x)
    # Restoring torques on the shaft (core's SpringParameters convention, eq. 5).
    np.testing.assert_allclose(physics.spring_torques,
                               [-K * math.sinh(A * (x - q1)), -K * math.sinh(A * (x - q2))])


def test_preset_table_of_section_7():
    # sigma(p) = 2 a k cosh(a p) for the shaft at the motors' mean.
    for preset, sigma in ((0.0, 0.30), (0.19, 0.58), (0.575, 7.2)):
        physics = QbmovePhysics(QbmovePhysicsParams(springs=(SpringParameters(0.0222, 6.7328),
                                                             SpringParameters(0.0222, 6.7328))),
                                motor_positions=(preset, -preset), shaft_position=0.0)
        assert physics.stiffness == pytest.approx(sigma, rel=0.03)


def test_asymmetric_springs_equilibrium():
    springs = (SpringParameters(k=0.03, a=6.0), SpringParameters(k=0.02, a=7.5))
    params = QbmovePhysicsParams(springs=springs, shaft_coulomb=0.0)
    physics = QbmovePhysics(params, motor_positions=(0.3, -0.3), seed=2)
    settle(physics, 3.0)

    def residual(x):
        return 0.03 * math.sinh(6.0 * (x - 0.3)) + 0.02 * math.sinh(7.5 * (x + 0.3))

    expected = optimize.brentq(residual, -0.3, 0.3)
    assert physics.shaft_position == pytest.approx(expected, abs=1e-6)
    assert physics.static_equilibrium() == pytest.approx(expected, abs=1e-9)
    assert abs(expected) > 1e-3         # not the symmetric answer


def test_external_torque_deflects_by_the_spring_law():
    params = QbmovePhysicsParams(shaft_coulomb=0.0)
    physics = QbmovePhysics(params, motor_positions=(0.3, -0.3))
    physics.external_torque = 0.2
    settle(physics, 3.0)
    x = physics.shaft_position
    # Balance: 0.2 = k sinh(a (x - 0.3)) + k sinh(a (x + 0.3)).
    assert K * math.sinh(A * (x - 0.3)) + K * math.sinh(A * (x + 0.3)) == pytest.approx(
        0.2, rel=1e-5)


def test_coulomb_friction_holds_small_deflections():
    physics = QbmovePhysics(motor_positions=(0.0, 0.0), shaft_position=0.02)
    # Restoring torque 2 k sinh(a * 0.02) = 0.0061 N·m < f_c = 0.01 N·m: the shaft stays.
    assert 2 * K * math.sinh(A * 0.02) < 0.01
    settle(physics, 1.0)
    assert physics.shaft_position == pytest.approx(0.02, abs=1e-12)
    # A bigger deflection breaks away and comes back into the friction band.
    physics.set_shaft_state(0.15)
    settle(physics, 2.0)
    band = math.asinh(0.01 / (2 * K)) / A      # where 2 k sinh(a x) = f_c
    assert abs(physics.shaft_position) <= band + 1e-6
    assert physics.shaft_position != pytest.approx(0.15)


def test_motor_speed_limit_and_disabled_motors():
    # (+-1 rad of opposed motors is beyond the deflection stop, tested below.)
    params = QbmovePhysicsParams(motor_max_speed=2.0, max_deflection=math.inf)
    physics = QbmovePhysics(params)
    physics.set_motor_references(1.0, -1.0)
    settle(physics, 0.2)
    np.testing.assert_allclose(physics.motor_positions, [0.0, 0.0])   # off: they hold
    physics.motors_enabled = True
    settle(physics, 0.1)
    # Far from the reference the servo saturates at 2 rad/s: 0.2 rad after 0.1 s.
    np.testing.assert_allclose(physics.motor_positions, [0.2, -0.2], atol=1e-6)
    settle(physics, 2.0)
    np.testing.assert_allclose(physics.motor_positions, [1.0, -1.0], atol=1e-6)


def test_currents_follow_spring_torque_with_sign_and_noise():
    params = QbmovePhysicsParams(current_noise=0.0, friction_current=0.0)
    physics = QbmovePhysics(params, motor_positions=(0.4, -0.4), shaft_position=0.0)
    physics.motors_enabled = True
    settle(physics, 0.5)
    tau = physics.spring_torques
    # i = c_t * tau, tau the spring's torque on the shaft: motor 1 (above the shaft) pushes up
    # against its spring.
    np.testing.assert_allclose(physics.motor_currents, 1.5 * tau, rtol=1e-3)
    assert physics.motor_currents[0] > 0 > physics.motor_currents[1]
    noisy = [QbmovePhysics(motor_positions=(0.4, -0.4), seed=s) for s in (1, 1, 2)]
    for p in noisy:
        p.motors_enabled = True
        settle(p, 0.05)
    np.testing.assert_array_equal(noisy[0].motor_currents, noisy[1].motor_currents)
    assert not np.array_equal(noisy[0].motor_currents, noisy[2].motor_currents)


def test_wear_changes_a_spring_at_run_time():
    physics = QbmovePhysics(QbmovePhysicsParams(shaft_coulomb=0.0), motor_positions=(0.3, -0.3))
    settle(physics, 1.0)
    assert abs(physics.shaft_position) < 1e-6
    physics.set_spring(0, k=0.04)       # spring 1 stiffer: shaft moves toward motor 1
    settle(physics, 2.0)
    assert physics.shaft_position > 0.02
    assert physics.params.springs[0].k == 0.04 and physics.params.springs[1].k == K
    with pytest.raises(ValueError):
        physics.set_spring(0, k=-1.0)


def test_stiff_preset_stays_stable():
    # Near the max preset the stiffness is tens of N·m/rad: sub-stepping keeps it bounded.
    physics = QbmovePhysics(QbmovePhysicsParams(shaft_coulomb=0.0, max_deflection=math.inf),
                            motor_positions=(0.8, -0.8), shaft_position=0.2)
    settle(physics, 1.0)
    assert abs(physics.shaft_position) < 1e-3
    assert math.isfinite(physics.shaft_velocity)


def reference_shaft(x0, v0, q, torques, dt, damping, inertia=1.0e-3):
    """Integrate J x'' = tau_ext - sum k sinh(a (x - q_i)) - b x' finely, torque held per dt."""
    def rhs(_t, state, tau_ext):
        x, v = state
        elastic = K * math.sinh(A * (x - q[0])) + K * math.sinh(A * (x - q[1]))
        return [v, (tau_ext - elastic - damping * v) / inertia]

    # Steps of a fraction of the oscillation period (the default first step overflows sinh).
    omega = math.sqrt(2 * A * K * math.cosh(A * max(abs(q[0] - x0), abs(q[1] - x0))) / inertia)
    state, out = [x0, v0], []
    for tau_ext in torques:
        sol = integrate.solve_ivp(rhs, (0.0, dt), state, method='DOP853', rtol=1e-11,
                                  atol=1e-14, args=(tau_ext,), first_step=0.01 / omega,
                                  max_step=1.0 / omega)
        state = list(sol.y[:, -1])
        out.append(state[0])
    return np.array(out)


@pytest.mark.parametrize('preset', [1.75, 2.2, 2.876])
def test_stiff_shaft_matches_a_fine_reference_integration(preset):
    # Motors held at +-preset rad (S = 2.7e4 .. 5.4e7 N·m/rad: explicit sub-steps of 39 us
    # down to 0.9 us, all beyond stiff_substep), a torque varying every 1 ms step that deflects
    # the shaft by up to 2 mrad (above the encoder quantum), the shaft released off its
    # equilibrium: every step's shaft angle agrees with a tight DOP853 solution, to 5 % of the
    # deflection (0.07 encoder quanta; what remains at 2.876 rad is the phase of the 37 kHz
    # free oscillation, whose amplitude-dependent frequency the linearisation leaves out).
    # Without the deflection stop: the exponential integrator at states the stop excludes.
    params = QbmovePhysicsParams(shaft_coulomb=0.0, max_deflection=math.inf)
    physics = QbmovePhysics(params, motor_positions=(preset, -preset), shaft_position=0.0)
    stiffness = physics.stiffness
    assert 0.2 * math.sqrt(params.shaft_inertia / stiffness) < params.stiff_substep
    amplitude = 2.0e-3
    physics.set_shaft_state(0.5 * amplitude)
    dt, steps = 1.0e-3, 20
    torques = [amplitude * stiffness * math.sin(2 * math.pi * 50.0 * i * dt)
               for i in range(steps)]
    got = []
    for tau in torques:
        physics.external_torque = tau
        physics.step(dt)
        got.append(physics.shaft_position)
    expected = reference_shaft(0.5 * amplitude, 0.0, (preset, -preset), torques, dt, 0.05)
    error = np.max(np.abs(np.array(got) - expected))
    print(f'preset {preset} rad: S {stiffness:.3g} N·m/rad, max |x - x_ref| {error:.3g} rad '
          f'of a {amplitude:.3g} rad deflection')
    assert error <= 0.05 * amplitude


@pytest.mark.parametrize('stop', [0.8, math.inf])
def test_max_co_contraction_with_a_varying_load_costs_bounded_cpu(stop):
    # qbadmin -s 20000,-20000 (clamped to +-15000 wire ticks = +-2.876 rad).  With the
    # deflection stop (the default) the motors stall 0.8 rad from the shaft; without it the
    # springs reach S ~ 5e7 N·m/rad, where the explicit sub-step is below 1 us.  One simulated
    # second of the board (motors travelling out, then held, the load changing every cycle)
    # must cost at most 10 % of a core; the loop gives up at twice that so a regression fails
    # fast.
    physics = QbmovePhysicsParams(max_deflection=stop)
    board = QbmoveBoard(BoardConfig(device_id=1, watchdog_period=0, physics=physics))
    board.receive(qp.encode_activate(1, True))
    board.receive(qp.encode_set_inputs(1, 15000, -15000))
    bound = 0.1
    # This thread's CPU time: the process's would count whatever other threads an earlier test
    # in the same worker left spinning.
    start = time.thread_time()
    cycles = 0
    while cycles < 1000 and time.thread_time() - start < 2 * bound:
        board.physics.external_torque = 5.0 * math.sin(2 * math.pi * 3.0 * cycles * 1e-3)
        board.cycle()
        cycles += 1
    cpu = (time.thread_time() - start) / (cycles * 1e-3)
    q1, q2, x = board.physics.angles()
    print(f'stop {stop} rad: {cycles} cycles, CPU {cpu:.3f} s per simulated second, '
          f'q {q1:.3f} {q2:.3f} rad, S {board.physics.stiffness:.3g} N·m/rad')
    assert cycles == 1000 and cpu <= bound
    assert math.isfinite(x)
    if math.isinf(stop):
        # (internal frame: FW-ADV stores the references negated)
        assert abs(q1) == pytest.approx(2.876, abs=0.01) and q2 == pytest.approx(-q1, abs=0.01)
        assert abs(x) < 0.01
    else:
        # Both motors stalled at the stop; the load (up to 5 N·m, near the stops' 5.3 N·m)
        # moves the shaft and the motors with it.
        assert abs(q1 - q2) == pytest.approx(2 * stop, abs=0.01)
        assert max(abs(x - q1), abs(x - q2)) <= stop + 1e-9


def test_deflection_stop_bounds_the_springs():
    # The stop (0.8 rad, qbmove-protocol.md §7): motors driven to +-2.876 rad stall 0.8 rad
    # from the shaft, and a load beyond the springs' torque at the stop (2 k sinh(0.8 a) =
    # 5.3 N·m) leaves the shaft against the stop, at rest, not beyond.
    physics = QbmovePhysics()
    physics.motors_enabled = True
    physics.set_motor_references(2.876, -2.876)
    settle(physics, 1.0)
    np.testing.assert_allclose(physics.motor_positions, [0.8, -0.8], atol=1e-9)
    assert physics.stiffness == pytest.approx(2 * A * K * math.cosh(0.8 * A), rel=1e-9)
    assert physics.stiffness < 40.0
    physics.external_torque = 8.0
    settle(physics, 0.5)
    # The shaft pushed until spring 2 (motor at -0.8) is at its stop; motor 1 follows to
    # within 0.8 rad of it, on to its own reference.
    x = physics.shaft_position
    q1, q2 = physics.motor_positions
    assert x == pytest.approx(q2 + 0.8, abs=1e-9) and physics.shaft_velocity == 0.0
    assert abs(x - q1) <= 0.8 + 1e-9
    physics.external_torque = 0.0
    settle(physics, 1.0)
    # Unloaded, the springs bring the shaft back between the motors (eq. 4).
    assert physics.shaft_position == pytest.approx(0.5 * sum(physics.motor_positions),
                                                   abs=1e-3)
    with pytest.raises(ValueError, match='max_deflection'):
        QbmovePhysicsParams(max_deflection=0.0)


def test_encoder_quantisation():
    tick = 2 * math.pi / 65536
    assert encoder_ticks(0.0) == 0
    assert encoder_ticks(15.9 * tick) == 0
    assert encoder_ticks(16.1 * tick) == 16
    assert encoder_ticks(-0.1 * tick) == -16
    assert encoder_ticks(2 * math.pi) == 65536           # multi-turn
    assert encoder_ticks(1000.5 * 16 * tick) == 16000


def test_invalid_parameters():
    with pytest.raises(ValueError):
        QbmovePhysicsParams(shaft_inertia=0.0)
    with pytest.raises(ValueError):
        SpringParameters(k=math.nan)
    with pytest.raises(ValueError):
        QbmovePhysics(motor_positions=(0.0,))
    with pytest.raises(ValueError):
        QbmovePhysics().step(-1.0)


def test_the_simulator_uses_cores_spring_type_and_sign():
    # One spring type: the physics' torques are SpringParameters.torque (restoring torque on
    # the shaft) at the true deflections, its stiffness SpringParameters.stiffness summed.
    springs = (SpringParameters(k=0.03, a=6.0), SpringParameters(k=0.02, a=7.5))
    physics = QbmovePhysics(QbmovePhysicsParams(springs=springs),
                            motor_positions=(0.3, -0.1), shaft_position=0.05)
    assert physics.params.springs == springs
    deflections = [0.05 - 0.3, 0.05 + 0.1]
    np.testing.assert_allclose(physics.spring_torques,
                               [s.torque(d) for s, d in zip(springs, deflections)], rtol=1e-15)
    assert physics.spring_torques[0] > 0.0   # shaft below motor 1: pulled up
    assert physics.stiffness == pytest.approx(
        sum(float(s.stiffness(d)) for s, d in zip(springs, deflections)), rel=1e-15)
    assert QbmovePhysicsParams().springs == (SpringParameters(), SpringParameters())
    with pytest.raises(TypeError, match=r'springs\[1\] must be SpringParameters'):
        QbmovePhysicsParams(springs=(SpringParameters(), (0.02, 7.0)))
