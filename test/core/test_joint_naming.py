"""Joint names of a board in this package's scheme and qbrobotics' (core/joint_naming.py)."""

import pytest

from vsa_ros.core.joint_naming import (
    board_joints, boards_in, check_scheme, find_board, joint_names, motor_index)

QBROBOTICS = ['qbmove2_motor_1_joint', 'qbmove2_motor_2_joint', 'qbmove2_shaft_joint',
              'qbmove2_stiffness_preset_virtual_joint']


def test_both_schemes_name_a_board_and_find_it_back():
    ours = board_joints('qbmove2')
    assert ours.measured == ('qbmove2_motor1', 'qbmove2_motor2', 'qbmove2_shaft')
    assert ours.preset == ''
    theirs = board_joints('qbmove2', 'qbrobotics')
    assert [*theirs.measured, theirs.preset] == QBROBOTICS
    assert find_board(ours.measured, 'qbmove2') == ours
    assert find_board(QBROBOTICS, 'qbmove2') == theirs
    assert find_board(QBROBOTICS[:2], 'qbmove2') is None  # no shaft: not a measurement
    assert find_board(QBROBOTICS, 'qbmove3') is None


def test_boards_are_found_in_either_scheme_and_other_joints_ignored():
    names = QBROBOTICS + ['j1_motor1', 'j1_motor2', 'j1_shaft', 'gripper_joint', 'x_shaft']
    assert boards_in(names) == ['j1', 'qbmove2']
    assert boards_in(['qbmove2_stiffness_preset_virtual_joint']) == []


def test_driver_names_and_motor_commands_in_both_schemes():
    assert joint_names(['a', 'b'], 'qbrobotics') == [
        'a_motor_1_joint', 'a_motor_2_joint', 'a_shaft_joint',
        'b_motor_1_joint', 'b_motor_2_joint', 'b_shaft_joint']
    index = motor_index(['a', 'b'])
    assert index['b_motor2'] == index['b_motor_2_joint'] == (1, 1)
    assert index['a_motor_1_joint'] == (0, 0)
    assert 'a_shaft' not in index and 'a_stiffness_preset_virtual_joint' not in index


def test_an_unknown_scheme_is_refused_by_name():
    with pytest.raises(ValueError, match=r"one of \['vsa_ros', 'qbrobotics'\], got 'ros2_"):
        check_scheme('ros2_control')
    with pytest.raises(ValueError, match='joint_naming'):
        board_joints('a', 'qb')
