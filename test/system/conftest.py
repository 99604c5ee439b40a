"""Helpers for system tests: the installed executables, run as a user runs them."""

import os
from pathlib import Path
import shutil
import sys

import pytest

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent


@pytest.fixture
def executable():
    """Return a function mapping an executable name to its path in this venv."""
    def find(name):
        # The venv's bin (pip), PATH, then colcon's install/vsa_ros/lib/vsa_ros (apt ROS).
        path = BIN / name
        if not path.exists():
            path = shutil.which(name)
        if not path:
            prefixes = filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep))
            path = next((candidate for candidate in
                         (Path(p) / 'lib' / 'vsa_ros' / name for p in prefixes)
                         if candidate.is_file()), None)
        assert path, f'{name} is not installed (run scripts/setup_venv.sh)'
        return str(path)
    return find


@pytest.fixture
def ros_env(tmp_path):
    """Return an environment for child ROS processes on this worker's own DDS domain."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(int(os.environ['VSA_TEST_DOMAIN_BASE']) + 9)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_LOG_DIR'] = str(tmp_path / 'ros_log')
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(REPO / 'config' / 'fastdds_profile.xml')
    env['PYTHONUNBUFFERED'] = '1'
    return env
