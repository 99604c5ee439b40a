"""
A shutdown at any moment ends a node or vsa_bag_play cleanly: exit 0, no traceback (issue 15, 10).

The same race made test/system/test_node_startup.py flaky.

rclpy's SIGINT handler shuts the context down from another thread; these tests make the context
shut down at the two moments that raced with it, deterministically, in a node process run by
``vsa_ros.nodes.runner.spin_node``.
"""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest
import rclpy
from rclpy.context import Context
from ros_process_client import node_process, process_client
from test_bags import serialized_joint_states, write_bag
from vsa_test_support import wait_for

from vsa_ros.tools.bag_play import BagPlayer

# A node whose on_start (autostart's place) or timer callback shuts the context down, as a
# SIGINT arriving at that moment does, and then carries on as the real code does.
SCRIPT = """
import sys
import rclpy
from rclpy.node import Node
from std_msgs.msg import String
from vsa_ros.nodes.runner import spin_node

moment = sys.argv[1]


class Probe(Node):
    def __init__(self):
        super().__init__('shutdown_probe')
        self.pub = self.create_publisher(String, 'probe', 10)
        if moment == 'callback':
            self.create_timer(0.01, self.tick)

    def tick(self):
        rclpy.shutdown()                    # SIGINT's handler, between two statements
        self.pub.publish(String(data='x'))  # "publisher's context is invalid"


def on_start(node):
    if moment == 'before_spin':
        node.get_logger().info('autostart: configure failed; retrying every 0.2 s')
        rclpy.shutdown()                    # SIGINT right after that line, before spin


spin_node(Probe, on_start=on_start)
print('exited cleanly')
"""


@pytest.mark.parametrize('moment', ['before_spin', 'callback'])
def test_a_shutdown_racing_with_the_node_exits_0_without_a_traceback(ros_env, moment):
    done = subprocess.run([sys.executable, '-c', SCRIPT, moment], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert 'Traceback' not in output and 'exited cleanly' in output, output


# A node whose timer callback holds a bare lock almost all the time, as vsa_sim's arm does through
# contextlib.ExitStack (where an exception between the lock's __enter__ and the registration of
# its exit leaves it held).  A KeyboardInterrupt raised by the SIGINT inside the callback would
# leave the lock held, and a destroy_node that takes it would hang.
HOLDING_SCRIPT = """
import threading
import time
from rclpy.node import Node
from vsa_ros.nodes.runner import spin_node


class Holder(Node):
    def __init__(self):
        super().__init__('lock_holder')
        self.lock = threading.Lock()
        self.callbacks = 0
        self.create_timer(0.001, self.tick)

    def tick(self):
        self.lock.acquire()
        self.callbacks += 1
        if self.callbacks == 20:
            print('holding', flush=True)
        deadline = time.perf_counter() + 0.02
        while time.perf_counter() < deadline:
            pass
        self.lock.release()

    def destroy_node(self):
        print('lock free at destroy:', self.lock.acquire(timeout=2.0), flush=True)
        super().destroy_node()


spin_node(Holder)
"""


def test_sigint_does_not_raise_inside_a_callback(ros_env):
    # Issue 13: vsa_sim hung for ever in its bus's stop, a port lock held by nobody.
    with node_process([sys.executable, '-c', HOLDING_SCRIPT], ros_env) as node:
        assert node.wait_for_output('holding'), node.output
        returncode = node.interrupt()
    assert returncode == 0, node.output
    assert 'lock free at destroy: True' in node.output, node.output
    assert 'Traceback' not in node.output, node.output


# A node with a service and no timer: nothing but the SIGINT wakes its executor's wait.
IDLE_SCRIPT = """
from rclpy.node import Node
from std_srvs.srv import Trigger
from vsa_ros.nodes.runner import spin_node


class Idle(Node):
    def __init__(self):
        super().__init__('idle_probe')
        self.create_service(Trigger, 'probe', lambda request, response: response)
        print('ready', flush=True)


spin_node(Idle)
"""


def test_a_node_without_timers_exits_on_every_sigint(ros_env):
    # rclpy's signal thread can wake the wait before it shuts the context down; executor.spin()
    # then waited for ever (stiffness_shaper: 1 SIGINT in 12 hung; a CI run failed on it).
    for attempt in range(10):
        with node_process([sys.executable, '-c', IDLE_SCRIPT], ros_env) as node:
            assert node.wait_for_output('ready'), node.output
            returncode = node.interrupt(timeout=5.0)
        assert returncode == 0, (attempt, node.output)


@pytest.mark.parametrize('name, arguments, service', [
    ('qbmove_driver', ['-p', 'port:=/nonexistent/ttyUSB9', '-p', 'autostart:=true'],
     '/qbmove_driver/get_info'),
    ('lwpr_controller', ['-p', "joint_names:=['qbmove1']", '-p', 'torque_constant:=0.6667',
                         '-p', 'command_period:=0.001'], '/lwpr_controller/save_model'),
    ('stiffness_shaper', [], '/stiffness_shaper/shape_stiffness'),
    ('stiffness_estimator', ['-p', 'publish_rate:=1000.0'], '/stiffness_estimator/reset'),
    ('vsa_sim', ['-p', 'publish_rate:=1000.0'], '/vsa_sim/perturb'),
])
def test_every_node_exits_0_on_sigint_while_running(executable, ros_env, tmp_path, name,
                                                    arguments, service):
    if name == 'vsa_sim':
        arguments = arguments + ['-p', f'link_dir:={tmp_path}']
    with node_process([executable(name), '--ros-args', *arguments], ros_env) as node, \
            process_client(ros_env['ROS_DOMAIN_ID']) as client:
        # Running: its service is in the graph (it spins), and it keeps publishing meanwhile.
        assert wait_for(lambda: not node.alive() or service in dict(
            client.node.get_service_names_and_types()), timeout=30.0), node.output
        assert node.alive(), node.output
        returncode = node.interrupt()
    assert returncode == 0, node.output
    assert 'Traceback' not in node.output, node.output


@pytest.mark.parametrize('delay', [0.0, 0.1, 0.25, 0.5, 0.9])
def test_vsa_sim_exits_0_on_sigint_at_any_moment(executable, ros_env, tmp_path, delay):
    # Issue 13: one SIGINT in five printed "publisher's context is invalid".  Five runs, the
    # signal at staggered moments after the ports line (printed just before spinning), while
    # it perturbs and publishes wrench, pose, true stiffness and diagnostics fast.
    arguments = ['-p', f'link_dir:={tmp_path}', '-p', 'perturb_on_start:=true',
                 '-p', 'publish_rate:=1000.0', '-p', 'true_stiffness_rate:=200.0',
                 '-p', 'diagnostics_period:=0.05', '-p', 'n_boards:=2']
    with node_process([executable('vsa_sim'), '--ros-args', *arguments], ros_env) as node:
        assert node.wait_for_output('"ports"'), node.output
        time.sleep(delay)   # the staggered moment of the SIGINT is the test's variable
        returncode = node.interrupt()
    assert returncode == 0, node.output
    assert 'Traceback' not in node.output and 'Error' not in node.output, node.output


@pytest.fixture
def sparse_bag(tmp_path):
    """Return a bag of 100 joint_states 50 ms apart: the player mostly waits (and ticks /clock)."""
    path = tmp_path / 'sparse'
    write_bag(path, '/joint_states', [i * 50_000_000 for i in range(100)],
              serialized_joint_states([(0.05 * i, 0.0, 0.0, 0.0, 0.0, 0.0) for i in range(100)]))
    return path


def test_the_player_stops_when_the_context_shuts_down_under_it(sparse_bag):
    # A SIGINT while vsa_bag_play waited between messages: the /clock publish of its wait loop
    # raised "publisher's context is invalid" (a traceback, rc 1, in 3 of 6 runs).
    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ['VSA_TEST_DOMAIN_BASE']) + 8)
    node = rclpy.create_node('player', context=context)
    try:
        player = BagPlayer(node, str(sparse_bag), clock_rate=1000.0)
        shut_down = threading.Thread(target=lambda: wait_for(lambda: player.published >= 3)
                                     and context.try_shutdown())
        shut_down.start()
        count = player.play()
        shut_down.join()
        assert 3 <= count < 100
    finally:
        node.destroy_node()
        context.try_shutdown()


def ignore_sigint():
    """Start a child with SIGINT ignored, as a shell starts a background job (``cmd &``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def test_vsa_bag_play_exits_0_on_sigint_while_playing(executable, ros_env, sparse_bag):
    # Started as a background job, Python raises no KeyboardInterrupt: rclpy's handler only
    # shuts the context down, and the next /clock publish raised (rc 1, traceback).
    command = [executable('vsa_bag_play'), str(sparse_bag), '--delay', '0', '--clock', '1000']
    with node_process(command, ros_env, preexec_fn=ignore_sigint) as player, \
            process_client(ros_env['ROS_DOMAIN_ID']) as client:
        # Playing: its /clock publisher is in the graph.
        assert wait_for(lambda: not player.alive() or client.node.count_publishers('/clock'),
                        timeout=30.0), player.output
        assert player.alive(), player.output
        returncode = player.interrupt()
    assert returncode == 0, player.output
    assert 'Traceback' not in player.output, player.output
