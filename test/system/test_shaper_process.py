"""A running solve of the stiffness_shaper process never holds up SIGINT (issue 15, 2)."""

import os
import signal
import time

import pytest
from ros_process_client import node_process, process_client
from vsa_interfaces.srv import ShapeStiffness
from vsa_test_support import wait_for


def cpu_seconds(pid):
    """Return the user + system CPU time process ``pid`` has used [s] (/proc/<pid>/stat)."""
    with open(f'/proc/{pid}/stat') as stat:
        fields = stat.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


@pytest.mark.parametrize('signal_number', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_a_long_solve_stops_the_shaper_at_once(executable, ros_env,
                                                               signal_number):
    command = [executable('stiffness_shaper'), '--ros-args', '-p', 'solve_time_budget:=600.0']
    with node_process(command, ros_env) as shaper, \
            process_client(ros_env['ROS_DOMAIN_ID']) as client:
        assert shaper.wait_for_output('stiffness_shaper ready'), shaper.output
        service = client.node.create_client(ShapeStiffness, '/stiffness_shaper/shape_stiffness')
        assert service.wait_for_service(timeout_sec=20.0)
        # Unreachable, and slow to give up on: the 1000 starts (the request's bound) take
        # about 40 s on one idle core, so only stopping the running solve ends it in time.
        used = cpu_seconds(shaper.process.pid)
        future = service.call_async(ShapeStiffness.Request(
            target_x=0.15, target_y=0.2, target_kx=1e6, target_ky=1e-3, n_starts=1000))
        # The solve is under way: the node, otherwise idle, computes (it logs nothing).
        assert wait_for(lambda: cpu_seconds(shaper.process.pid) > used + 1.0, timeout=30.0)
        assert not future.done(), future.result()
        assert shaper.alive(), shaper.output
        interrupted = time.monotonic()
        returncode = shaper.interrupt(timeout=30.0, signal_number=signal_number)
        stopped_after = time.monotonic() - interrupted
        client.node.destroy_client(service)
    assert returncode == 0, shaper.output
    assert stopped_after < 15.0, (stopped_after, shaper.output)   # before: the whole solve
    assert 'Traceback' not in shaper.output, shaper.output
