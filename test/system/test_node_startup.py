"""Refused parameters stop a node at start with one clear line and exit status 1."""

import signal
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


def test_driver_autostart_waits_for_a_missing_port_and_stops_cleanly(executable, ros_env,
                                                                     tmp_path):
    process = subprocess.Popen(
        [executable('qbmove_driver'), '--ros-args', '-p', f'port:={tmp_path / "ttyUSB9"}',
         '-p', 'autostart:=true', '-p', 'reconnect_period:=0.2'],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines = []
        for line in process.stdout:  # the node logs the retry, then keeps running
            lines.append(line)
            if 'retrying every 0.2 s' in line:
                break
        assert process.poll() is None, ''.join(lines)
    finally:
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=20)
    assert process.returncode == 0, ''.join(lines) + output
    assert 'Traceback' not in ''.join(lines) + output
