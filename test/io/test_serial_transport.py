"""
SerialTransport and QbmoveBus without boards: a pyserial loop URL, a pty that vanishes, no port.

Moved from test/sim/test_qbmove_bus.py: nothing here needs a simulated board.
"""

import os
import time

import numpy as np
import pytest

from vsa_ros.io.driver_config import DriverConfig
from vsa_ros.io.qbmove_bus import QbmoveBus
from vsa_ros.io.serial_transport import SerialTransport, TransportError


def test_transport_on_a_loop_url_round_trips_and_times_out():
    transport = SerialTransport('loop://', timeout=0.01)
    with transport:
        transport.write(b'\x3a\x3a\x01\x02\x00\x00')
        assert transport.read(6) == b'\x3a\x3a\x01\x02\x00\x00'
        start = time.monotonic()
        assert transport.read(1, timeout=0.02) == b''
        assert time.monotonic() - start >= 0.015
    assert not transport.is_open


def test_transport_reports_a_vanished_pty_and_the_bus_reopens_later():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    transport = SerialTransport(path, timeout=0.01)
    transport.open()
    os.write(master, b'ab')
    assert transport.read(2) == b'ab'
    os.close(master)                 # the adapter is unplugged
    with pytest.raises(TransportError):
        transport.read(1, timeout=0.05)
    assert not transport.is_open and transport.disconnect_count == 1
    os.close(slave)
    # Flushing a vanished pty raises termios.error (EIO) in pyserial: also a TransportError.
    master, slave = os.openpty()
    transport = SerialTransport(os.ttyname(slave), timeout=0.01)
    transport.open()
    os.close(master)
    with pytest.raises(TransportError):
        transport.reset_input_buffer()
    assert not transport.is_open
    os.close(slave)
    bus = QbmoveBus(DriverConfig(port='/nonexistent/qbmove-port', reconnect_period=0.2))
    with pytest.raises(TransportError):
        bus.open()
    assert not bus.ensure_open()
    result = bus.cycle()
    assert not result.port_open and not result.ok.any()
    assert np.all(np.isnan(result.positions))
