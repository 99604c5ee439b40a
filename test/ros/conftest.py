"""Fixtures for in-process rclpy tests: a private Context per test, nodes destroyed before it."""

import itertools
import os

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

# Offsets 7-9 of the worker's block belong to tests that start processes or a context of their
# own (a process can outlive its test by a moment and would join the next test's graph).
_domain_offsets = itertools.cycle(range(7))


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
