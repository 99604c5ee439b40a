"""
Byte transport to a qbmove bus over pyserial, with disconnect detection and reopening.

``SerialTransport`` opens ``serial.serial_for_url(port, ...)``, so a USB adapter
(``/dev/ttyUSB0``), a pseudo-terminal path of the simulator, or pyserial's ``loop://`` all work
(style.md, rule 4).  It adds what the request/response loop of ``QbmoveBus`` needs and pyserial
lacks: a per-call read timeout that costs no ``tcsetattr`` (pyserial reconfigures the port on
every ``timeout`` assignment), and one exception type, ``TransportError``, for every way a port
can vanish (unplugged adapter, closed pty, EIO).
"""

from __future__ import annotations

import errno
import logging
import os
import select
import time

import serial

try:
    from termios import error as _TermiosError
except ImportError:  # not POSIX
    class _TermiosError(Exception):
        pass

__all__ = ['SerialTransport', 'TransportError']

_log = logging.getLogger(__name__)

# errno values that mean "try again", not "the port is gone".
_RETRY_ERRNOS = frozenset((errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR))
# What a vanished port raises: pyserial wraps most errors, but tcflush/tcgetattr on a closed pty
# raise termios.error (EIO), which is not an OSError.
_PORT_ERRORS = (serial.SerialException, OSError, _TermiosError)


class TransportError(OSError):
    """The port could not be opened, or failed while in use (unplugged, closed, I/O error)."""


class SerialTransport:
    """
    One serial port at a fixed line setting (8N1, no flow control, qbmove-protocol.md §3.8).

    Parameters
    ----------
    port : str
        Device path or pyserial URL.
    baudrate : int
        Line speed [baud].
    timeout : float
        Default read timeout [s] when ``read`` is called without one.
    exclusive : bool
        Lock the port against other processes where the platform supports it (the official
        qbAPI opens exclusively too, §12).

    """

    def __init__(self, port: str, baudrate: int = 2_000_000, timeout: float = 0.01,
                 exclusive: bool = True) -> None:
        if not isinstance(port, str) or not port:
            raise ValueError('port must be a non-empty path or URL')
        if timeout <= 0:
            raise ValueError(f'timeout must be positive, got {timeout}')
        self.port = port
        self.baudrate = int(baudrate)
        self.timeout = float(timeout)
        self.exclusive = exclusive
        self._serial: serial.SerialBase | None = None
        self._fd: int | None = None
        self._fallback_timeout: float | None = None
        #: Times the port was opened successfully (1 after the first open).
        self.open_count = 0
        #: Times an open port failed and was closed by ``TransportError``.
        self.disconnect_count = 0

    # ------------------------------------------------------------------------- open/close

    @property
    def is_open(self) -> bool:
        """Whether the port is open and has not failed."""
        return self._serial is not None

    def open(self) -> None:  # noqa: A003 (pyserial's name)
        """Open the port; raises ``TransportError`` if it does not exist or cannot be opened."""
        if self._serial is not None:
            return
        kwargs = {'baudrate': self.baudrate, 'bytesize': serial.EIGHTBITS,
                  'parity': serial.PARITY_NONE, 'stopbits': serial.STOPBITS_ONE,
                  'timeout': self.timeout, 'write_timeout': max(self.timeout, 0.1),
                  'xonxoff': False, 'rtscts': False, 'dsrdtr': False}
        try:
            try:
                port = serial.serial_for_url(self.port, exclusive=self.exclusive, **kwargs)
            except (TypeError, ValueError):
                # A URL handler that does not know the exclusive flag.
                port = serial.serial_for_url(self.port, **kwargs)
        except (*_PORT_ERRORS, ValueError) as error:
            raise TransportError(f'cannot open {self.port}: {error}') from error
        # FTDI adapters answer a request ~1 ms sooner in low-latency mode (§6); a pty and
        # loop:// refuse the ioctl (ENOTTY), which is harmless.
        try:
            port.set_low_latency_mode(True)
        except (AttributeError, NotImplementedError, ValueError, *_PORT_ERRORS):
            pass
        self._serial = port
        fileno = getattr(port, 'fileno', None)
        try:
            self._fd = fileno() if fileno is not None else None
        except (AttributeError, *_PORT_ERRORS):
            self._fd = None
        self._fallback_timeout = self.timeout
        self.open_count += 1
        _log.debug('opened %s at %d baud (fd %s)', self.port, self.baudrate, self._fd)

    def close(self) -> None:
        """Close the port (idempotent)."""
        port, self._serial, self._fd = self._serial, None, None
        if port is not None:
            try:
                port.close()
            except _PORT_ERRORS:
                pass

    def reopen(self) -> None:
        """Close and open again; raises ``TransportError`` while the port is still absent."""
        self.close()
        self.open()

    def _fail(self, what: str, error: BaseException) -> TransportError:
        self.disconnect_count += 1
        self.close()
        return TransportError(f'{what} on {self.port} failed: {error}')

    def _require_open(self) -> serial.SerialBase:
        if self._serial is None:
            raise TransportError(f'{self.port} is not open')
        return self._serial

    # ----------------------------------------------------------------------------- I/O

    def write(self, data: bytes | bytearray | memoryview) -> None:
        """Write all of ``data``; raises ``TransportError`` if the port fails."""
        port = self._require_open()
        fd = self._fd
        if fd is None:
            try:
                port.write(data)
            except _PORT_ERRORS as error:
                raise self._fail('write', error) from error
            return
        view = memoryview(data)
        deadline = None
        while view:
            try:
                written = os.write(fd, view)
            except OSError as error:
                if error.errno not in _RETRY_ERRNOS:
                    raise self._fail('write', error) from error
                written = 0
            view = view[written:]
            if view:
                # Output buffer full (non-blocking fd): wait until it drains, bounded.
                if deadline is None:
                    deadline = time.monotonic() + max(self.timeout, 0.1)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise self._fail('write', TimeoutError('output buffer stays full'))
                try:
                    select.select([], [fd], [], left)
                except OSError as error:
                    raise self._fail('write', error) from error

    def read(self, size: int, timeout: float | None = None) -> bytes:
        """
        Read up to ``size`` bytes, returning early only when the timeout expires.

        Parameters
        ----------
        size : int
            Bytes wanted.
        timeout : float, optional
            Seconds to wait in total; default the transport's ``timeout``; 0 returns what is
            already buffered.

        """
        port = self._require_open()
        if timeout is None:
            timeout = self.timeout
        fd = self._fd
        if fd is None:
            return self._read_fallback(port, size, timeout)
        data = b''
        try:
            # Fast path: the bytes are often already there (one os.read, no select).  With
            # VMIN = VTIME = 0 (pyserial's setting) an empty read only means "nothing yet".
            data = os.read(fd, size)
        except OSError as error:
            if error.errno not in _RETRY_ERRNOS:
                raise self._fail('read', error) from error
        if len(data) >= size or timeout <= 0:
            return data
        chunks = [data] if data else []
        have = len(data)
        deadline = time.monotonic() + timeout
        while have < size:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                ready, _, _ = select.select([fd], [], [], left)
            except InterruptedError:
                continue
            except (OSError, ValueError) as error:
                raise self._fail('read', error) from error
            if not ready:
                break
            try:
                chunk = os.read(fd, size - have)
            except BlockingIOError:
                continue
            except OSError as error:
                if error.errno in _RETRY_ERRNOS:
                    continue
                raise self._fail('read', error) from error
            if not chunk:
                # Readable but empty: Linux's way of saying the device went away.
                raise self._fail('read', EOFError('port returned no data (disconnected)'))
            chunks.append(chunk)
            have += len(chunk)
        return b''.join(chunks)

    def _read_fallback(self, port: serial.SerialBase, size: int, timeout: float) -> bytes:
        # URL handlers without a file descriptor (loop://, socket://): pyserial's own read.
        try:
            if timeout != self._fallback_timeout:
                port.timeout = timeout
                self._fallback_timeout = timeout
            return port.read(size)
        except _PORT_ERRORS as error:
            raise self._fail('read', error) from error

    def read_until_silence(self, silence: float, first_timeout: float,
                           max_bytes: int = 16384) -> bytes:
        """
        Read until no byte arrives for ``silence`` seconds (unframed replies, §1.5, §4.3).

        Parameters
        ----------
        silence : float
            Gap that ends the reply [s].
        first_timeout : float
            How long to wait for the first byte [s].
        max_bytes : int
            Stop after this many bytes.

        """
        data = bytearray(self.read(1, first_timeout))
        if not data:
            return b''
        while len(data) < max_bytes:
            chunk = self.read(max_bytes - len(data), 0)
            if not chunk:
                chunk = self.read(1, silence)
                if not chunk:
                    break
            data += chunk
        return bytes(data)

    @property
    def in_waiting(self) -> int:
        """Bytes received and not read yet."""
        port = self._require_open()
        try:
            return port.in_waiting
        except _PORT_ERRORS as error:
            raise self._fail('in_waiting', error) from error

    def reset_input_buffer(self) -> None:
        """Discard received, unread bytes (stale replies)."""
        port = self._require_open()
        try:
            port.reset_input_buffer()
        except _PORT_ERRORS as error:
            raise self._fail('reset_input_buffer', error) from error

    def __enter__(self) -> SerialTransport:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
