"""Fixtures for in-process rclpy tests: a private Context per test, nodes destroyed before it."""

import itertools
import os

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

_domain_offsets = itertools.cycle(range(10))


@pytest.fixture
def ros_context():
    """Yield an initialised private rclpy Context on this worker's own DDS domain."""
    context = Context()
    domain_id = int(os.environ['VSA_TEST_DOMAIN_BASE']) + next(_domain_offsets)
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture
def ros_executor(ros_context):
    """
    Yield a SingleThreadedExecutor on the test's context; its nodes are destroyed afterwards.

    Single-threaded as the nodes' executables spin (rclpy 7.1's MultiThreadedExecutor busy-loops
    while a callback waits in its pool, ros2/rclpy#1452). Nodes left alive would stay in later
    tests' graphs (ros2-from-pip.md), so every node added to the executor is destroyed before the
    context shuts down.
    """
    executor = SingleThreadedExecutor(context=ros_context)
    try:
        yield executor
    finally:
        nodes = list(executor.get_nodes())
        executor.shutdown(timeout_sec=2.0)
        for node in nodes:
            node.destroy_node()
