"""
QbmoveBus and SerialTransport against hand-made bytes on a real pty (issue 15 test gaps).

A responder thread on the pty's master side plays a board that answers wrongly on purpose, so
checks the simulator never trips are exercised: a correct-length reply from another board ID, a
transport read that must never return more than asked, and the motor clamp of the boards' codecs
on the bus's own calls (cycle, set_inputs), which no node test reaches (the node's commands pass
the worker).
"""

import math
import os
import threading
import time

import numpy as np
import pytest

from vsa_test_support import wait_for

from vsa_ros.core import qbmove_protocol as qp
from vsa_ros.core.qbmove_protocol import DeviceTimeoutError
from vsa_ros.io.driver_config import DriverConfig
from vsa_ros.io.qbmove_bus import QbmoveBus
from vsa_ros.io.serial_transport import SerialTransport
from vsa_ros.sim.pty_bus import PtyBus
from vsa_ros.sim.qbmove_board import BoardConfig

RAD_PER_INTERNAL_TICK = 2 * math.pi / 65536


def reply_frame(device_id, command, payload):
    """Return a reply frame: '::', ID, LEN, CMD, payload, XOR checksum (§1.2)."""
    body = bytes([command]) + payload
    return b'::' + bytes([device_id, len(body) + 1]) + body + bytes([qp.checksum(body)])


@pytest.fixture
def pty():
    """Yield (master fd, slave path) of a raw pty; closed afterwards."""
    master, slave = os.openpty()
    os.set_blocking(master, False)
    try:
        yield master, os.ttyname(slave)
    finally:
        os.close(master)
        os.close(slave)


class Responder(threading.Thread):
    """Answer every request on the master side with ``answer(request_bytes)``."""

    def __init__(self, master, answer):
        super().__init__(daemon=True)
        self.master, self.answer, self.requests = master, answer, 0
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            try:
                data = os.read(self.master, 4096)
            except BlockingIOError:
                time.sleep(0.0005)   # the responder's poll of a non-blocking master
                continue
            except OSError:
                return
            if data:
                self.requests += 1
                os.write(self.master, self.answer(data))


def test_a_correct_length_reply_from_another_id_is_not_taken(pty):
    master, path = pty
    # Board 2 answers every request, with a frame exactly as long as board 1's would be.
    wrong = reply_frame(2, qp.Command.GET_MEASUREMENTS, bytes(6))
    assert len(wrong) == 12
    responder = Responder(master, lambda request: wrong)
    responder.start()
    bus = QbmoveBus(DriverConfig(port=path, timeout=0.02, retries=1))
    bus.open()
    try:
        with pytest.raises(DeviceTimeoutError):
            bus.get_measurements(1)
        assert bus.boards[1].counters.stale >= 1
        assert bus.boards[1].counters.replies == 0
        assert responder.requests >= 2           # asked, and asked again
    finally:
        responder.stop.set()
        bus.close()
        responder.join(timeout=2.0)


def test_the_right_reply_after_a_stranger_is_taken(pty):
    master, path = pty
    ticks = (100).to_bytes(2, 'big', signed=True) * 3
    replies = reply_frame(2, qp.Command.GET_MEASUREMENTS, bytes(6)) + \
        reply_frame(1, qp.Command.GET_MEASUREMENTS, ticks)
    responder = Responder(master, lambda request: replies)
    responder.start()
    bus = QbmoveBus(DriverConfig(port=path, timeout=0.05, retries=0))
    bus.open()
    try:
        positions = bus.get_measurements(1)
        np.testing.assert_allclose(positions, [100 * 2 * RAD_PER_INTERNAL_TICK] * 3)
        assert bus.boards[1].counters.stale == 1
    finally:
        responder.stop.set()
        bus.close()
        responder.join(timeout=2.0)


def test_transport_read_never_returns_more_than_asked(pty):
    master, path = pty
    transport = SerialTransport(path, timeout=1.0)
    transport.open()
    try:
        os.write(master, b'0123456789')
        assert transport.read(4) == b'0123'
        # Two bytes now, ten more while the read waits: still exactly the four asked for.
        os.write(master, b'ab')
        later = threading.Timer(0.05, os.write, (master, b'cdefghijkl'))
        later.start()
        assert transport.read(6) == b'456789'
        assert transport.read(4) == b'abcd'
        later.join()
        assert transport.read(8) == b'efghijkl'
        assert transport.read(1, timeout=0.02) == b''
    finally:
        transport.close()


def test_transport_read_split_across_chunks_returns_exactly_size(pty):
    master, path = pty
    transport = SerialTransport(path, timeout=1.0)
    transport.open()
    try:
        os.write(master, b'xy')
        later = threading.Timer(0.05, os.write, (master, b'z' * 10))
        later.start()
        # The first os.read gets 2 bytes; the rest arrives later, more than needed.
        assert transport.read(5) == b'xyzzz'
        later.join()
        assert transport.read(7, timeout=0.2) == b'z' * 7
    finally:
        transport.close()


def test_the_bus_clamps_motor_references_itself():
    # The codec's limits on the bus's own calls, whatever a caller sends (the node's commands
    # are clamped when they reach the worker, so no node test reaches this path).
    with PtyBus([[BoardConfig(device_id=1)]]) as sim:
        port = sim.port()
        bus = QbmoveBus(DriverConfig(port=port.path, timeout=0.03,
                                     motor_limits=(-0.5, 0.4)))
        bus.open()
        try:
            bus.read_board_config(1)
            assert bus.activate(1, True)
            bus.cycle(np.array([[2.0, -3.0]]))
            board = port.board(1)

            def references():
                with port.lock:   # FW-ADV stores references negated (§3.5)
                    return -np.asarray(board.internal_references()) * RAD_PER_INTERNAL_TICK

            assert wait_for(lambda: np.allclose(references(), [0.4, -0.5], atol=1e-3))
            bus.set_inputs(1, -7.0, 7.0)
            assert wait_for(lambda: np.allclose(references(), [-0.5, 0.4], atol=1e-3))
        finally:
            bus.close()
