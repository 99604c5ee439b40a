"""Fixtures for in-process rclpy tests: a private Context per test, nodes destroyed before it."""

import itertools
import os

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor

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
    Yield a MultiThreadedExecutor on the test's context; its nodes are destroyed afterwards.

    Nodes left alive would stay in later tests' graphs (ros2-from-pip.md), so every node added to
    the executor is destroyed before the context shuts down.
    """
    executor = MultiThreadedExecutor(num_threads=4, context=ros_context)
    try:
        yield executor
    finally:
        nodes = list(executor.get_nodes())
        executor.shutdown(timeout_sec=2.0)
        for node in nodes:
            node.destroy_node()
