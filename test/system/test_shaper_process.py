"""A running solve of the stiffness_shaper process never holds up SIGINT (issue 15, 2)."""

import signal
import time

import pytest
from ros_process_client import node_process, process_client
from vsa_interfaces.srv import ShapeStiffness


@pytest.mark.parametrize('signal_number', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_a_long_solve_stops_the_shaper_at_once(executable, ros_env,
                                                               signal_number):
    command = [executable('stiffness_shaper'), '--ros-args', '-p', 'solve_time_budget:=600.0']
    with node_process(command, ros_env) as shaper, \
            process_client(ros_env['ROS_DOMAIN_ID']) as client:
        assert shaper.wait_for_output('stiffness_shaper ready'), shaper.output
        service = client.node.create_client(ShapeStiffness, '/stiffness_shaper/shape_stiffness')
        assert service.wait_for_service(timeout_sec=20.0)
        # Unreachable (softer than any configuration): all 1000 starts would take tens of s.
        service.call_async(ShapeStiffness.Request(
            target_x=0.15, target_y=0.2, target_kx=0.01, target_ky=0.01, n_starts=2147483647))
        time.sleep(1.0)   # the solve is under way (nothing to wait on: it logs nothing)
        assert shaper.alive(), shaper.output
        interrupted = time.monotonic()
        returncode = shaper.interrupt(timeout=30.0, signal_number=signal_number)
        stopped_after = time.monotonic() - interrupted
        client.node.destroy_client(service)
    assert returncode == 0, shaper.output
    assert stopped_after < 15.0, (stopped_after, shaper.output)   # before: never (> 30 s)
    assert 'Traceback' not in shaper.output, shaper.output
