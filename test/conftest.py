"""Test-wide settings: quiet, local-only ROS 2 and one DDS domain per xdist worker."""

import os
import tempfile

# Set before any test module imports rclpy: discovery stays on this machine, logs stay out of
# ~/.ros, and parallel workers never see each other's nodes (ros2-from-pip.md, "Tests with rclpy").
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='vsa_ros_test_log_'))
_worker = os.environ.get('PYTEST_XDIST_WORKER', 'gw0')
_worker_index = int(_worker[2:]) if _worker.startswith('gw') and _worker[2:].isdigit() else 0
# Domains 0-101 are valid; each worker gets a block of ten.
os.environ['VSA_TEST_DOMAIN_BASE'] = str(10 + 10 * (_worker_index % 9))
