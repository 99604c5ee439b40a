"""vsa_shape against a running stiffness_shaper, both as separate processes over DDS."""

import signal
import subprocess

import numpy as np
import pytest
from ros_process_client import node_process, process_client
from vsa_test_support import wait_for

from vsa_ros.core.kinematics import PlanarArm


@pytest.fixture
def shaper_process(executable, ros_env):
    process = subprocess.Popen([executable('stiffness_shaper')], env=ros_env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    yield process
    process.send_signal(signal.SIGINT)
    try:
        output, _ = process.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
    assert process.returncode == 0, output


def run_shape(executable, env, *args):
    return subprocess.run([executable('vsa_shape'), *args, '--timeout', '20'], env=env,
                          capture_output=True, text=True, timeout=60)


def test_vsa_shape_prints_the_solution(executable, ros_env, shaper_process):
    # Table 1, case T1-2 (method.md), from its q0.
    done = run_shape(executable, ros_env, '0.0241', '0.3564', '1', '440', '--weights', '0', '1',
                     '--q0', '0.9472', '0.8972', '-0.2472', '0.9054', '--starts', '1')
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith('success')
    q = np.array([float(v) for v in lines[2].split()[2:]])
    k = np.array([float(v) for v in lines[3].split()[2:]])
    # The printed solution, checked independently through the kinematics (eq. 7-10); the
    # printout has 4 decimals, hence the tolerances.
    arm = PlanarArm([0.1] * 4)
    np.testing.assert_allclose(arm.fk(q), [0.0241, 0.3564], atol=2e-4)
    assert arm.cartesian_stiffness(q, k)[1, 1] == pytest.approx(440.0, rel=0.02)


def test_vsa_shape_reports_an_unreachable_target(executable, ros_env, shaper_process):
    done = run_shape(executable, ros_env, '0.6', '0.0', '100', '100')
    assert done.returncode == 1
    assert 'FAILED' in done.stdout and 'workspace' in done.stdout


def test_vsa_shape_without_a_shaper_says_so(executable, ros_env):
    done = subprocess.run([executable('vsa_shape'), '0.1', '0.2', '10', '10', '--timeout', '1'],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert 'not available' in done.stderr


def test_sigint_while_waiting_ends_vsa_shape_without_a_traceback(executable, ros_env):
    # A user gives up on an absent shaper: before, rclpy's 'context is invalid' traceback, rc 1.
    command = [executable('vsa_shape'), '0.1', '0.2', '10', '10', '--timeout', '60']
    with node_process(command, ros_env) as shape, \
            process_client(ros_env['ROS_DOMAIN_ID']) as client:
        # Waiting for the service: its node is in the graph.
        assert wait_for(lambda: not shape.alive()
                        or 'vsa_shape' in client.node.get_node_names(), timeout=30.0)
        assert shape.alive(), shape.output
        returncode = shape.interrupt()
    assert returncode == 2, shape.output       # no answer (the documented status)
    assert 'Traceback' not in shape.output, shape.output
    assert 'vsa_shape: interrupted before an answer' in shape.output, shape.output
