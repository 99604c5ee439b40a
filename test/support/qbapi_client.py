"""
A client that talks to a port the way qbrobotics' legacy qbAPI v6 does on Linux.

Written from qbmove-protocol.md §12 and §3.9 (not from the project's driver, so the simulator
is checked against the official client's habits, not against our own):

- open with ``O_RDWR | O_NOCTTY``, ``TIOCEXCL``, a raw line (``cfmakeraw``), VMIN = VTIME = 0,
  at 2 000 000 baud (or 460 800);
- before every write, drain what is pending (FIONREAD + read);
- a framed reply: busy-poll FIONREAD for at most 4 ms until 4 header bytes are there, read them,
  then busy-poll at most 4 ms more for LEN bytes; a reply not complete by then is *late* (the
  API reports an error) and counted;
- text replies (GET_INFO, ``? CR LF``, GET_PARAM_LIST index 0): sleep 200 ms, then read in
  50 ms slices until a slice brings nothing;
- ACTIVATE then GET_ACTIVATE 1 ms later; SET_INPUTS, ACTIVATE and SET_WATCHDOG expect no reply.
"""

from __future__ import annotations

import array
import fcntl
import os
import struct
import termios
import time
import tty

from vsa_ros.core import qbmove_protocol as qp

#: qbAPI's Linux READ_TIMEOUT per busy-wait [s] (§3.9).
READ_TIMEOUT = 0.004
_SPEEDS = {2_000_000: termios.B2000000, 460_800: termios.B460800}


class QbApiClient:
    """
    One open port, used as qbAPI uses it; counts requests and late or bad replies.

    Parameters
    ----------
    path : str
        Port to open.
    baudrate : int
        2 000 000 (the v6 default) or 460 800.

    """

    def __init__(self, path: str, baudrate: int = 2_000_000) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        fcntl.ioctl(self.fd, termios.TIOCEXCL)
        tty.setraw(self.fd)
        attrs = termios.tcgetattr(self.fd)
        attrs[4] = attrs[5] = _SPEEDS[baudrate]
        attrs[6][termios.VMIN] = 0
        attrs[6][termios.VTIME] = 0
        termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        self.requests = 0
        self.late = 0
        self.bad = 0
        #: Seconds from the end of each write to the complete header (framed replies only).
        self.latencies: list[float] = []

    def close(self) -> None:
        """Close the port."""
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __enter__(self) -> QbApiClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------- raw access

    def pending(self) -> int:
        """Return the number of bytes waiting (FIONREAD)."""
        buf = array.array('i', [0])
        fcntl.ioctl(self.fd, termios.FIONREAD, buf, True)
        return buf[0]

    def _read(self, n: int) -> bytes:
        try:
            return os.read(self.fd, n)
        except BlockingIOError:
            return b''

    def drain(self) -> bytes:
        """Read and drop what is pending, as qbAPI does before every write."""
        out = b''
        while self.pending():
            out += self._read(4096)
        return out

    def write(self, data: bytes) -> None:
        """Drain, then write ``data`` (a request)."""
        self.drain()
        os.write(self.fd, data)

    def _busy_read(self, n: int, start: float) -> bytes:
        # Busy-wait on FIONREAD until n bytes are there or READ_TIMEOUT has passed.
        while self.pending() < n:
            if time.perf_counter() - start > READ_TIMEOUT:
                return self._read(n)
        return self._read(n)

    def request(self, data: bytes) -> bytes | None:
        """
        Write a request and read its framed reply as RS485read does.

        Returns the frame (header, LEN bytes) or None when it was late or malformed.
        """
        self.requests += 1
        self.write(data)
        start = time.perf_counter()
        header = self._busy_read(4, start)
        if len(header) < 4:
            self.late += 1
            return None
        self.latencies.append(time.perf_counter() - start)
        if header[:2] != b'::':
            self.bad += 1
            return None
        body = self._busy_read(header[3], time.perf_counter())
        if len(body) < header[3]:
            self.late += 1
            return None
        frame = header + body
        expected_id = data[2]
        if (expected_id and frame[2] != expected_id) or qp.checksum(body[:-1]) != body[-1]:
            self.bad += 1
            return None
        return frame

    def read_text(self) -> bytes:
        """Read a text reply: 200 ms, then 50 ms slices until one brings nothing (§3.9)."""
        time.sleep(0.2)
        out = b''
        while True:
            chunk = b''
            while self.pending():
                chunk += self._read(4096)
            if not chunk:
                return out
            out += chunk
            time.sleep(0.05)

    # ----------------------------------------------------------------- commands

    def ping(self, device_id: int) -> bool:
        """Return whether ``device_id`` answered a ping in time."""
        frame = self.request(qp.encode_ping(device_id))
        return frame is not None and frame[4] == qp.Command.PING

    def list_devices(self, ids: range = range(1, 128), passes: int = 1) -> list[int]:
        """Ping every ID in ``ids``, ``passes`` times over those not found; return the found."""
        found: set[int] = set()
        for _ in range(passes):
            found |= {i for i in ids if i not in found and self.ping(i)}
        return sorted(found)

    def get_info(self, device_id: int) -> str:
        """Return the INFO_ALL text of ``device_id`` (framed request, unframed text)."""
        self.write(qp.encode_get_info(device_id))
        return self.read_text().decode('ascii', 'replace')

    def info_all(self) -> str:
        """Return what ``? CR LF`` brings back (the one-board info of qbadmin's ping)."""
        self.write(b'?\r\n')
        return self.read_text().decode('ascii', 'replace')

    def get_param_list(self, device_id: int) -> bytes:
        """Return the raw parameter-list reply (header included)."""
        self.write(qp.encode_get_param_list(device_id))
        return self.read_text()

    def get_measurements(self, device_id: int) -> tuple[int, int, int] | None:
        """Return the three wire positions, or None (late or bad)."""
        frame = self.request(qp.encode_get_measurements(device_id))
        return None if frame is None else struct.unpack('>3h', frame[5:11])

    def get_currents(self, device_id: int) -> tuple[int, int] | None:
        """Return the two currents [mA], or None."""
        frame = self.request(qp.encode_get_currents(device_id))
        return None if frame is None else struct.unpack('>2h', frame[5:9])

    def get_inputs(self, device_id: int) -> tuple[int, int] | None:
        """Return the two references as GET_INPUTS reports them, or None."""
        frame = self.request(qp.encode_get_inputs(device_id))
        return None if frame is None else struct.unpack('>2h', frame[5:9])

    def set_inputs(self, device_id: int, motor1: int, motor2: int) -> None:
        """Send SET_INPUTS (no reply)."""
        self.write(qp.encode_set_inputs(device_id, motor1, motor2))

    def activate(self, device_id: int, on: bool) -> int | None:
        """ACTIVATE, 1 ms, GET_ACTIVATE (as commActivate); return the mask read back."""
        self.write(qp.encode_activate(device_id, on))
        time.sleep(0.001)
        return self.get_activate(device_id)

    def get_activate(self, device_id: int) -> int | None:
        """Return the on/off mask, or None."""
        frame = self.request(qp.encode_get_activate(device_id))
        return None if frame is None else frame[5]

    def set_watchdog(self, device_id: int, centiseconds: int) -> None:
        """Send SET_WATCHDOG with ``centiseconds / 2`` as qbAPI does (no reply)."""
        self.write(qp.encode_set_watchdog(device_id, centiseconds))
