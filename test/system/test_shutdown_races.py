"""
A shutdown at any moment ends a node cleanly: exit 0, no traceback (issue 15, 10).

The same race made test/system/test_node_startup.py flaky.

rclpy's SIGINT handler shuts the context down from another thread; these tests make the context
shut down at the two moments that raced with it, deterministically, in a node process run by
``vsa_ros.nodes.runner.spin_node``.
"""

import subprocess
import sys

import pytest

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
