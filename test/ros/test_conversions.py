"""
vsa_ros.nodes.conversions directly: every field lands where its name says (issue 15 test gaps).

Expected values are written out by hand from the message definitions and the driver's naming
(<name>_motor1, <name>_motor2, <name>_shaft); a swap of motor 1 and motor 2 (positions or
efforts) or of boards fails here, not only somewhere downstream.
"""

import math

from builtin_interfaces.msg import Time
import numpy as np
import pytest
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from vsa_interfaces.msg import JointReferences

from vsa_ros.nodes import conversions
from vsa_ros.nodes.conversions import (
    CommandError,
    joint_measurements_from_joint_state,
    joint_references_from_msg,
    joint_state_from_measurements,
    JointReferenceError,
    make_cartesian_stiffness,
    motor_command_index,
    motor_commands_from_joint_state,
    motor_commands_to_joint_state,
    names_text,
)

POSITIONS = [[0.11, 0.12, 0.13], [0.21, 0.22, 0.23]]
CURRENTS = [[1.1, 1.2], [2.1, 2.2]]


def test_driver_joint_state_puts_each_motor_and_current_under_its_own_name():
    msg = joint_state_from_measurements(['left', 'right'], POSITIONS, CURRENTS,
                                        stamp=Time(sec=3, nanosec=5))
    assert list(msg.name) == ['left_motor1', 'left_motor2', 'left_shaft',
                              'right_motor1', 'right_motor2', 'right_shaft']
    assert list(msg.position) == [0.11, 0.12, 0.13, 0.21, 0.22, 0.23]
    effort = list(msg.effort)
    assert effort[0:2] == [1.1, 1.2] and effort[3:5] == [2.1, 2.2]
    assert math.isnan(effort[2]) and math.isnan(effort[5])     # shaft torque: not measured
    assert list(msg.velocity) == []
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 5)


def test_controller_reads_back_what_the_driver_wrote():
    msg = joint_state_from_measurements(['left', 'right'], POSITIONS, CURRENTS)
    out = joint_measurements_from_joint_state(msg, ['right', 'absent', 'left'])
    np.testing.assert_array_equal(out[0], [0.21, 0.22, 0.23, 2.1, 2.2])
    assert np.all(np.isnan(out[1]))
    np.testing.assert_array_equal(out[2], [0.11, 0.12, 0.13, 1.1, 1.2])


def test_measurements_without_efforts_have_nan_currents():
    msg = JointState(name=['j_motor1', 'j_motor2', 'j_shaft'], position=[0.1, 0.2, 0.3])
    out = joint_measurements_from_joint_state(msg, ['j'])
    np.testing.assert_array_equal(out[0, :3], [0.1, 0.2, 0.3])
    assert np.all(np.isnan(out[0, 3:]))


def test_motor_commands_round_trip_by_name_in_any_order():
    index = motor_command_index(['left', 'right'])
    msg = JointState(name=['right_motor2', 'left_motor1', 'other_motor1'],
                     position=[-0.5, 0.25, 9.0])
    refs, unknown = motor_commands_from_joint_state(msg, index, 2)
    np.testing.assert_array_equal(refs, [[0.25, np.nan], [np.nan, -0.5]])
    assert unknown == ['other_motor1']
    back = motor_commands_to_joint_state(['left', 'right'], refs)
    assert list(back.name) == ['left_motor1', 'right_motor2']
    assert list(back.position) == [0.25, -0.5]


@pytest.mark.parametrize('names, positions, words', [
    (['left_motor1'], [0.1, 0.2], '1 names but 2 positions'),
    (['left_motor1', 'left_motor1'], [0.1, 0.2], 'twice'),
    (['left_motor2'], [math.nan], 'not a finite angle'),
])
def test_malformed_motor_commands_are_refused(names, positions, words):
    with pytest.raises(CommandError, match=words):
        motor_commands_from_joint_state(JointState(name=names, position=positions),
                                        motor_command_index(['left']), 1)


def test_joint_references_by_name_and_in_order():
    positions, stiffnesses = joint_references_from_msg(
        JointReferences(name=['b'], position=[0.3], stiffness=[4.0]), ['a', 'b'])
    assert math.isnan(positions[0]) and positions[1] == 0.3 and stiffnesses[1] == 4.0
    positions, stiffnesses = joint_references_from_msg(
        JointReferences(position=[0.1, 0.2], stiffness=[1.0, 2.0]), ['a', 'b'])
    assert list(positions) == [0.1, 0.2] and list(stiffnesses) == [1.0, 2.0]


def test_a_message_naming_thousands_of_unknown_joints_gives_a_short_error():
    names = [f'stranger_{i:05d}_' + 'x' * 20 for i in range(3000)]
    msg = JointReferences(name=names, position=[0.0] * 3000, stiffness=[1.0] * 3000)
    with pytest.raises(JointReferenceError) as error:
        joint_references_from_msg(msg, ['a'])
    assert len(str(error.value)) < 400 and '2995 more' in str(error.value)


def test_a_trajectory_naming_thousands_of_unknown_joints_gives_a_short_error():
    # The controller logs this error: with every name in it, a 90 kB warning line.
    names = [f'stranger_{i:05d}_' + 'x' * 20 for i in range(3000)]
    msg = JointTrajectory(joint_names=names,
                          points=[JointTrajectoryPoint(positions=[0.0] * 3000)])
    with pytest.raises(JointReferenceError) as error:
        conversions.joint_trajectory_from_msg(msg, ['a'])
    assert len(str(error.value)) < 400 and '2995 more' in str(error.value)


def test_names_text_is_bounded():
    assert names_text(['a', 'b']) == "['a', 'b']"
    text = names_text(['n' * 1000] * 3000)
    assert len(text) < 300 and text.endswith(', ... 2995 more]')


def test_cartesian_stiffness_message_fields_and_positive_definite():
    msg = make_cartesian_stiffness(Time(sec=1), 'base', [[300.0, 40.0], [40.0, 120.0]],
                                   'estimated', std_errors=[1.0, 2.0, 3.0], n_samples=7)
    assert (msg.k11, msg.k12, msg.k22) == (300.0, 40.0, 120.0)
    assert (msg.std_k11, msg.std_k12, msg.std_k22) == (1.0, 2.0, 3.0)
    assert msg.n_samples == 7 and msg.source == 'estimated' and msg.positive_definite
    assert not make_cartesian_stiffness(Time(), 'base', -np.eye(2), 'x').positive_definite
    assert conversions.stiffness_matrix(msg).tolist() == [[300.0, 40.0], [40.0, 120.0]]
