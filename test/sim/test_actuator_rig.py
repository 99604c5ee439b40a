"""
The Fig. 5 / Fig. 6 rig (vsa_ros/sim/actuator_rig.py): its measurement model and bookkeeping.

The learner must see what qbmove_driver publishes (12-bit encoders, qbmove-protocol.md §3.1, and
the board's filtered currents), never the simulator's true angles; tracking is scored against the
true state. Expected values come from the protocol's quantum, the reference's formula and the
training patterns' own length, not from the rig.
"""

import math

import numpy as np
import pytest

from vsa_ros.core.joint_learner import JointLearner
from vsa_ros.core.training_patterns import training_sequence
from vsa_ros.sim.actuator_rig import ActuatorRig, tracking_reference

K = 0.0223  # eq. 5
QUANTUM = 16 * 2 * math.pi / 65536  # 12-bit sensor: 16 internal ticks of 65536 per turn (§3.1)


def test_the_asymmetric_spring_is_the_chosen_one():
    assert [s.k for s in ActuatorRig().board.params.springs] == pytest.approx([K, 1.15 * K])
    rig = ActuatorRig(asymmetry=0.3, asymmetric_spring=0)
    assert [s.k for s in rig.board.params.springs] == pytest.approx([1.3 * K, K])
    rig.change_spring(1, 0.7)
    assert [s.k for s in rig.board.params.springs] == pytest.approx([1.3 * K, 0.7 * K])
    with pytest.raises(ValueError, match='factor'):
        rig.change_spring(1, 0.0)
    with pytest.raises(ValueError, match='asymmetric_spring'):
        ActuatorRig(asymmetric_spring=2)


def test_measurements_are_encoder_quanta_and_measured_currents():
    rig = ActuatorRig()
    rig.board.set_motor_references(0.3, -0.2)
    for _ in range(30):
        rig.board.step(0.01)
        t, q1, q2, x, i1, i2 = rig.measure()
        true = rig.board.angles()
        for measured, angle in zip((q1, q2, x), true):
            ticks = measured / QUANTUM
            assert ticks == pytest.approx(round(ticks), abs=1e-9)  # a whole quantum
            assert angle - QUANTUM <= measured <= angle  # the firmware truncates (floor)
        assert (i1, i2) == rig.board.currents()
        assert t == rig.t
    # Held at a preset, the springs load the motors: the currents are not zero.
    assert abs(i1) > 0.01 and abs(i2) > 0.01


def test_recording_without_learning_plays_the_whole_patterns_untouched_by_the_learner():
    rig = ActuatorRig()
    rows = []
    assert rig.train(step_deg=10.0, step_duration=0.4, learn=False, record=rows) == 0
    steps = len(training_sequence(step_deg=10.0, step_duration=0.4))
    assert len(rows) == round(steps * 0.4 / 0.01)
    assert rig.joint.learner.stats.offered == 0
    times = np.array([row[0] for row in rows])
    assert np.allclose(np.diff(times), 0.01)
    positions = np.array([row[1:4] for row in rows])
    assert np.allclose(positions / QUANTUM, np.round(positions / QUANTUM), atol=1e-6)


def test_tracking_is_scored_against_the_true_state_on_the_analytic_reference():
    rig = ActuatorRig(asymmetry=0.0)
    run = rig.track(JointLearner(), duration=3.0)
    t = np.arange(300) * 0.01
    assert np.allclose(run.time, t)
    assert np.allclose(run.position_reference, 0.8 * np.sin(2 * np.pi * t / 20.0))
    assert np.allclose(run.stiffness_reference, 4.0 + 3.0 * np.sin(2 * np.pi * t / 13.0))
    assert run.position[-1] == rig.board.shaft_position
    assert run.stiffness[-1] == rig.board.stiffness
    assert run.position_rms == pytest.approx(
        math.sqrt(np.mean((run.position - run.position_reference) ** 2)))
    assert run.stiffness_rms == pytest.approx(
        math.sqrt(np.mean((run.stiffness - run.stiffness_reference) ** 2)))
    # Symmetric nominal springs: the static model of the same springs is close (friction only);
    # a 15 % stiffer spring 2 adds about 0.15 * 4 / 2 N*m/rad to the true stiffness (eq. 5).
    assert run.position_rms < 0.015 and run.stiffness_rms < 0.1
    assert ActuatorRig(asymmetry=0.15).track(JointLearner(), duration=3.0).stiffness_rms > 0.2
    assert len(tracking_reference(3.0)[0]) == 300
