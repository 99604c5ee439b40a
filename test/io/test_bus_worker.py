"""BusWorker's command side without a board: references clamped by each board's codec, counted."""

import math

import numpy as np
import pytest

from vsa_ros.io.bus_worker import BusWorker
from vsa_ros.io.driver_config import DriverConfig
from vsa_ros.io.qbmove_bus import QbmoveBus


def make_worker(**settings):
    # The port is never opened: set_commands only stores references for the next cycle.
    return BusWorker(QbmoveBus(DriverConfig(port='loop://', device_ids=(1, 2), **settings)))


def test_set_commands_clamps_to_the_limits_and_returns_how_many():
    worker = make_worker(motor_limits=(-0.5, 0.4))
    clamped = worker.set_commands([[2.0, math.nan], [0.1, -3.0]])
    assert clamped == 2
    np.testing.assert_array_equal(worker.commands(), [[0.4, np.nan], [0.1, -0.5]])
    # NaN and inf leave an entry unchanged and are not counted; in-range values pass as given.
    assert worker.set_commands([[math.inf, 0.3], [math.nan, math.nan]]) == 0
    np.testing.assert_array_equal(worker.commands(), [[0.4, 0.3], [0.1, -0.5]])


def test_the_default_clamp_is_the_firmware_motor_limit():
    # qbmove-protocol.md §3.2: motor software limits +-164.8 deg = +-2.876 rad.
    worker = make_worker()
    assert worker.set_commands([[3.0, -3.0], [2.876, -2.876]]) == 2
    np.testing.assert_array_equal(worker.commands(), [[2.876, -2.876], [2.876, -2.876]])


def test_set_commands_refuses_a_wrong_shape_and_keeps_the_references():
    worker = make_worker()
    worker.set_commands([[0.1, 0.2], [0.3, 0.4]])
    with pytest.raises(ValueError, match=r'commands must have shape \(2, 2\)'):
        worker.set_commands([0.1, 0.2])
    np.testing.assert_array_equal(worker.commands(), [[0.1, 0.2], [0.3, 0.4]])
