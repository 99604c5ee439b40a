"""Refused parameters stop a node at start with one clear line and exit status 1."""

import subprocess

import pytest


@pytest.mark.parametrize('executable_name, arguments, words', [
    ('stiffness_shaper', ['-p', "joint_names:=['a', 'b']"], 'joint_names'),
    ('lwpr_controller', [], 'joint_names'),
    ('stiffness_estimator', ['-p', 'loss:=quadratic'], 'loss'),
])
def test_bad_parameters_exit_with_a_message(executable, ros_env, executable_name, arguments,
                                            words):
    done = subprocess.run([executable(executable_name), '--ros-args', *arguments], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1, done.stdout + done.stderr
    assert 'Traceback' not in done.stderr
    error_lines = [line for line in done.stderr.splitlines() if line.startswith('error: ')]
    assert len(error_lines) == 1 and words in error_lines[0], done.stderr
