"""
The qbmove bus: one serial port, several boards, request/response with timeouts and retries.

``QbmoveBus`` speaks the v6 protocol of qbmove-protocol.md through the codec in
``vsa_ros.core.qbmove_protocol`` (which alone turns ticks and mA into rad and A) over a
``SerialTransport``.  It serves the boards of one port sequentially under one lock (§10), flushes
stale input before a request only when the line may hold some (after an error or a reopen),
validates the ID, command and checksum of every reply, counts every error per board, and reopens
the port after an unplug (the path comes back: it retries every ``reconnect_period``).

The real-time loop that runs ``QbmoveBus.cycle`` at a fixed rate is ``BusWorker`` in
``vsa_ros.io.bus_worker``.

Units: rad and A at this module's interface; ticks and mA only inside each board's
``BoardCodec`` (built from its parameter list), which also clamps every motor reference.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from typing import Callable

import numpy as np
import numpy.typing as npt

from vsa_ros.core import qbmove_protocol as qp
from vsa_ros.core.qbmove_protocol import DeviceTimeoutError, Frame, ProtocolError
from vsa_ros.io.driver_config import DriverConfig
from vsa_ros.io.serial_transport import SerialTransport, TransportError

__all__ = ['BoardCounters', 'BoardStatus', 'CycleResult', 'QbmoveBus', 'TransportError']

_log = logging.getLogger(__name__)

# Total frame sizes of the replies the cycle expects (LEN + 4, §1.2, §2).
_LEN_MEASUREMENTS = 4 + 2 + 6
_LEN_CURRENTS = 4 + 2 + 4
_LEN_CURR_AND_MEAS = 4 + 2 + 10
_LEN_GET_ACTIVATE = 4 + 2 + 1
_LEN_PING = 4 + 2
_LEN_SET_INPUTS_ACK = 4 + 2 + 1
# Sent before the next request after a request got no reply at all.  A corrupted LEN byte makes
# a board's receiver swallow up to 128 following bytes (RECEIVE/UNLOAD, §1.6), i.e. the next
# requests, so one bad byte would cost several timeouts.  0xFF never forms a header, as an ID it
# is unloaded, as LEN it is > 128 (dropped), and as CMD it is unknown (ignored); 130 of them
# complete any pending packet: 0.65 ms of wire at 2 Mbaud.
_RESYNC = b'\xff' * 130
_NAN3 = (math.nan, math.nan, math.nan)
_NAN2 = (math.nan, math.nan)


@dataclasses.dataclass
class BoardCounters:
    """
    Error and traffic counters of one board (cumulative since the bus was created).

    Attributes
    ----------
    requests : int
        Requests that expect a reply.
    replies : int
        Requests answered with a valid reply.
    timeouts : int
        Attempts that got no byte at all before the timeout.
    checksum_errors : int
        Attempts whose reply failed the XOR checksum (§1.1).
    malformed : int
        Attempts with bytes but no valid reply: wrong ID/command/length, truncation, garbage.
    stale : int
        Valid frames that answered an earlier request (late replies), skipped.
    retries : int
        Attempts after the first.
    failures : int
        Requests that failed on every attempt.
    consecutive_failures : int
        Failed requests since the last success.

    """

    requests: int = 0
    replies: int = 0
    timeouts: int = 0
    checksum_errors: int = 0
    malformed: int = 0
    stale: int = 0
    retries: int = 0
    failures: int = 0
    consecutive_failures: int = 0

    def as_dict(self) -> dict[str, int]:
        """Return the counters as a name -> value dict."""
        return dataclasses.asdict(self)


@dataclasses.dataclass
class BoardStatus:
    """
    What the bus knows of one board.

    Attributes
    ----------
    device_id : int
        Board ID.
    codec : BoardCodec
        The board's unit conversions and motor reference clamp: resolutions of motor 1,
        motor 2, shaft (param 7, §3.1; 1 until the parameter list is read) and the driver's
        ``motor_limits``.
    responding : bool
        The board answered recently (False after ``unresponsive_after`` failed requests).
    motors_on : bool | None
        Last activation state read back or set (None: unknown).
    position_limits : tuple of float
        (inf1, sup1, inf2, sup2) [rad] from param 11, empty until read.
    max_stiffness : float | None
        Maximum motor co-contraction [rad] from get-info (§3.4).
    firmware_version : str | None
        From get-info.
    counters : BoardCounters
        Error counters.
    last_reply : float | None
        Monotonic time of the last valid reply [s].

    """

    device_id: int
    codec: qp.BoardCodec
    responding: bool = False
    motors_on: bool | None = None
    position_limits: tuple[float, ...] = ()
    max_stiffness: float | None = None
    firmware_version: str | None = None
    counters: BoardCounters = dataclasses.field(default_factory=BoardCounters)
    last_reply: float | None = None
    #: Marked silent after ``unresponsive_after`` failed requests in a row: then probed with a
    #: single attempt once per reconnect period instead of being polled every cycle.
    silent: bool = False
    next_probe: float = 0.0
    #: The watchdog period last set [s] (None: never set), re-sent when the board answers again.
    watchdog: float | None = None
    #: What the first ``read_board_config`` read (ID, parameter values, firmware, maximum
    #: stiffness); None until then.  A board must read back the same after a reopen.
    identity: tuple | None = None
    #: Motor references may be sent: true until the port is lost, then false until the board
    #: answered ``read_board_config`` with its ``identity`` (whatever now sits at the port
    #: path may be another device, §12 of qbmove-protocol.md on ptys and USB renumbering).
    verified: bool = True
    #: Why the board failed verification (None: it did not); cleared when the port is lost.
    identity_error: str | None = None
    #: Values of the parameter list last read, (index, values) pairs.
    param_values: tuple = ()
    #: Monotonic time of the next verification attempt of an unverified answering board [s].
    next_verify: float = 0.0

    @property
    def resolutions(self) -> tuple[int, int, int]:
        """Resolution shifts of motor 1, motor 2, shaft (param 7, §3.1), from the codec."""
        return self.codec.resolutions


@dataclasses.dataclass
class CycleResult:
    """
    The outcome of one bus cycle.

    Attributes
    ----------
    stamp : float
        Monotonic time the cycle began [s]; every reading was taken within ``duration`` after
        it (a retry after a timeout can take that long, so the end would misdate the first
        boards' readings).
    positions : ndarray, shape (n_boards, 3)
        Motor 1, motor 2, shaft positions [rad]; NaN rows for boards that did not answer.
    currents : ndarray, shape (n_boards, 2)
        Motor currents [A]; NaN where not read or not answered.
    ok : ndarray of bool, shape (n_boards,)
        The board's positions were read this cycle.
    port_open : bool
        The port was open for the cycle.
    recovered : tuple of int
        Indices of boards that answered again after being unresponsive, or after a reopen.
    duration : float
        Time the cycle took [s].

    """

    stamp: float
    positions: npt.NDArray[np.float64]
    currents: npt.NDArray[np.float64]
    ok: npt.NDArray[np.bool_]
    port_open: bool
    recovered: tuple[int, ...] = ()
    duration: float = 0.0


class QbmoveBus:
    """
    Request/response access to the qbmove boards on one serial port.

    Every public method takes the bus lock, so the worker thread and service callbacks can share
    one bus.  Methods that talk to one board raise ``DeviceTimeoutError`` (no valid reply after
    every attempt), ``ProtocolError`` (valid frames of the wrong kind) or ``TransportError``
    (port gone; the bus closes it and ``cycle``/``ensure_open`` reopen it later).

    Parameters
    ----------
    config : DriverConfig
        The port, its boards (in cycle order) and how to talk to them: ``baudrate``,
        ``timeout`` per attempt, ``attempts`` (1 + ``retries``, §3.9), ``read_currents``,
        ``combined_read`` (CMD 134 instead of CMD 133 + 132, §8.1), ``use_ack``
        (CMD_SET_INPUTS_ACK), ``motor_limits`` (the clamp of every motor reference [rad], by
        each board's ``BoardCodec``; the worker applies it when commands arrive and returns
        what it clamped), ``reconnect_period`` (between reopen attempts
        and probes of an unresponsive board), ``watchdog``.
    transport : SerialTransport, optional
        A ready transport; by default one is made for ``config.port``.
    unresponsive_after : int
        Consecutive failed requests after which a board counts as unresponsive; it is then
        probed once per ``reconnect_period`` with a single attempt, so a dead board costs the
        others one timeout per period instead of every cycle.
    clock : callable
        Monotonic clock [s] (injectable for tests).

    """

    def __init__(self, config: DriverConfig, *, transport: SerialTransport | None = None,
                 unresponsive_after: int = 3,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if not isinstance(config, DriverConfig):
            raise TypeError(f'config must be a DriverConfig, got {type(config).__name__}')
        self.config = config
        self.transport = transport if transport is not None else SerialTransport(
            config.port, baudrate=config.baudrate, timeout=config.timeout)
        ids = config.device_ids
        self.device_ids = ids
        self.unresponsive_after = max(1, int(unresponsive_after))
        self.clock = clock
        self.lock = threading.RLock()
        self.boards = {i: BoardStatus(i, qp.BoardCodec(config.motor_limits)) for i in ids}
        self._index = {i: k for k, i in enumerate(ids)}
        self._dirty = True
        self._resync_pending = False
        #: Resync fillers sent (after requests that got no reply).
        self.resyncs = 0
        self._next_reopen = 0.0
        self._recovered: list[int] = []
        #: Times the port was lost while open.
        self.disconnects = 0
        #: Successful reopenings after a loss.
        self.reconnects = 0
        self._ever_open = False
        # Inter-byte gap after which a partial or corrupted reply is given up (it costs a retry,
        # not a whole timeout).  At 2 Mbaud a byte takes 5 us; 2 ms tolerates scheduling noise.
        self._gap = min(self.config.timeout, 0.002)
        self._req_meas = [qp.encode_get_measurements(i) for i in ids]
        self._req_curr = [qp.encode_get_currents(i) for i in ids]
        self._req_both = [qp.encode_get_curr_and_meas(i) for i in ids]

    # --------------------------------------------------------------------------- port

    @property
    def is_open(self) -> bool:
        """Whether the port is open."""
        return self.transport.is_open

    def open(self) -> None:  # noqa: A003 (pyserial's name)
        """Open the port now; raises ``TransportError`` if it is absent."""
        with self.lock:
            self.transport.open()
            self._dirty = True
            self._ever_open = True

    def close(self) -> None:
        """Close the port."""
        with self.lock:
            self.transport.close()

    def ensure_open(self) -> bool:
        """Return whether the port is open, reopening it at most once per reconnect period."""
        with self.lock:
            if self.transport.is_open:
                return True
            now = self.clock()
            if now < self._next_reopen:
                return False
            self._next_reopen = now + self.config.reconnect_period
            try:
                self.transport.open()
            except TransportError as error:
                _log.debug('reopen of %s failed: %s', self.transport.port, error)
                return False
            self._dirty = True
            if self._ever_open:
                self.reconnects += 1
            self._ever_open = True
            # Every board must prove itself again; the cycle reports them as recovered, and
            # none gets motor references until its identity is read back (verify_identity).
            for board in self.boards.values():
                board.responding = False
                board.silent = False
                board.motors_on = None
                board.next_probe = 0.0
                board.verified = False
                board.identity_error = None
            return True

    def _lost(self, error: TransportError) -> None:
        self.disconnects += 1
        self.transport.close()
        self._next_reopen = self.clock() + self.config.reconnect_period
        for board in self.boards.values():
            board.responding = False
            board.verified = False
        _log.debug('lost %s: %s', self.transport.port, error)

    def _board(self, device_id: int) -> BoardStatus:
        try:
            return self.boards[device_id]
        except KeyError:
            raise ValueError(f'device_id {device_id} is not on this bus '
                             f'{list(self.device_ids)}') from None

    # ----------------------------------------------------------------- request/response

    def _write(self, data: bytes) -> None:
        try:
            self.transport.write(data)
        except TransportError as error:
            self._lost(error)
            raise

    def _flush_if_dirty(self) -> None:
        # reset_input_buffer is a syscall; after a clean exchange the line holds nothing, so
        # it is only needed after an error or a reopen (qbAPI flushes before every write, §3.9).
        if self._dirty:
            self.transport.reset_input_buffer()
            self._dirty = False

    def _transact(self, board: BoardStatus, request: bytes, command: int, reply_len: int,
                  attempts: int | None = None) -> Frame:
        """Send ``request`` and return the board's valid reply to ``command``."""
        counters = board.counters
        counters.requests += 1
        attempts = self.config.attempts if attempts is None else attempts
        try:
            for attempt in range(attempts):
                if attempt:
                    counters.retries += 1
                self._flush_if_dirty()
                self.transport.write(self._resync_prefix() + request)
                timeouts = counters.timeouts
                frame = self._read_reply(board, command, reply_len)
                if frame is not None:
                    self._replied(board)
                    return frame
                self._dirty = True
                if counters.timeouts != timeouts:
                    self._resync_pending = True
        except TransportError as error:
            self._lost(error)
            raise
        self._failed(board)
        raise DeviceTimeoutError(f'board {board.device_id} did not answer command {command} '
                                 f'after {attempts} attempts')

    def _replied(self, board: BoardStatus) -> None:
        counters = board.counters
        counters.replies += 1
        counters.consecutive_failures = 0
        board.last_reply = self.clock()
        board.silent = False
        if not board.responding:
            board.responding = True
            self._recovered.append(self._index[board.device_id])

    def _failed(self, board: BoardStatus) -> None:
        counters = board.counters
        counters.failures += 1
        counters.consecutive_failures += 1
        if counters.consecutive_failures >= self.unresponsive_after:
            board.responding = False
            board.silent = True
            board.next_probe = self.clock() + self.config.reconnect_period

    def _read_reply(self, board: BoardStatus, command: int, reply_len: int) -> Frame | None:
        device_id = board.device_id
        counters = board.counters
        deadline = self.clock() + self.config.timeout
        data = self.transport.read(reply_len, self.config.timeout)
        n = len(data)
        # Fast path: exactly the expected frame (the common case, no allocation beyond it).
        if (n == reply_len and data[0] == 0x3A and data[1] == 0x3A and data[2] == device_id
                and data[3] == reply_len - 4 and data[4] == command):
            chk = 0
            for byte in data[4:-1]:
                chk ^= byte
            if chk == data[-1]:
                return Frame(device_id, command, data[5:-1])
            counters.checksum_errors += 1
            return None
        if n == 0:
            counters.timeouts += 1
            return None
        return self._resync(board, command, bytearray(data), deadline)

    def _resync(self, board: BoardStatus, command: int, buf: bytearray,
                deadline: float) -> Frame | None:
        # Slow path: stale frames, split or corrupted replies.  Scan for '::' headers as the
        # codec's FrameParser does (§1.2), keep what may still complete, and give up after an
        # inter-byte gap instead of the full timeout.
        device_id = board.device_id
        counters = board.counters
        saw_bad_checksum = False
        pos = 0
        while True:
            need = 1
            while True:
                start = buf.find(b'::', pos)
                if start < 0:
                    pos = len(buf) - 1 if buf.endswith(b':') else len(buf)
                    break
                pos = start
                if len(buf) - start < 4:
                    need = 4 - (len(buf) - start)
                    break
                length = buf[start + 3]
                if length < 2:
                    pos = start + 1
                    continue
                end = start + 4 + length
                if end > len(buf):
                    need = end - len(buf)
                    break
                body = buf[start + 4:end - 1]
                if qp.checksum(body) != buf[end - 1]:
                    saw_bad_checksum = True
                    pos = start + 1
                    continue
                if buf[start + 2] == device_id and body[0] == command:
                    return Frame(device_id, command, bytes(body[1:]))
                counters.stale += 1
                pos = end
            del buf[:pos]
            pos = 0
            left = deadline - self.clock()
            wait = min(self._gap, left) if left > 0 else 0.0
            more = self.transport.read(need, wait) if wait > 0 else b''
            if not more:
                if saw_bad_checksum:
                    counters.checksum_errors += 1
                else:
                    counters.malformed += 1
                return None
            buf += more

    def _resync_prefix(self) -> bytes:
        if not self._resync_pending:
            return b''
        self._resync_pending = False
        self.resyncs += 1
        return _RESYNC

    def _write_unanswered(self, data: bytes) -> None:
        try:
            self._flush_if_dirty()
            self.transport.write(self._resync_prefix() + data)
        except TransportError as error:
            self._lost(error)
            raise

    # ---------------------------------------------------------------- single-board ops

    def ping(self, device_id: int, attempts: int | None = None) -> bool:
        """
        Return True if the board answers CMD_PING (§2).

        Parameters
        ----------
        device_id : int
            Board ID.
        attempts : int, optional
            Attempts (default the bus setting).

        """
        with self.lock:
            board = self._board(device_id)
            try:
                frame = self._transact(board, qp.encode_ping(device_id), qp.Command.PING,
                                       _LEN_PING, attempts)
                qp.decode_ping(frame)
            except (DeviceTimeoutError, ProtocolError):
                return False
            return True

    def get_activate(self, device_id: int) -> bool:
        """Return True if both motors of the board are on (CMD_GET_ACTIVATE, §2)."""
        with self.lock:
            board = self._board(device_id)
            frame = self._transact(board, qp.encode_get_activate(device_id),
                                   qp.Command.GET_ACTIVATE, _LEN_GET_ACTIVATE)
            try:
                board.motors_on = qp.decode_get_activate(frame)
            except ProtocolError:
                board.counters.malformed += 1
                raise
            return board.motors_on

    def activate(self, device_id: int, on: bool = True, verify: bool = True) -> bool:
        """
        Switch both motors on or off and return whether the board reports that state.

        CMD_ACTIVATE has no reply, and the firmware silently refuses to activate when an encoder
        reads beyond about 142.8 deg (§2 notes, §8.9), so the state is read back with
        CMD_GET_ACTIVATE, resending the command every few polls (Simulink retries 5 times,
        §5.3) until the state reads back or about 0.2 s have passed.

        Parameters
        ----------
        device_id : int
            Board ID.
        on : bool
            True powers the motors.
        verify : bool
            Read the state back; with False the result is True once the command is written.

        """
        with self.lock:
            board = self._board(device_id)
            # The new state takes effect at the next 1 ms firmware cycle, and GET replies are
            # built from the previous cycle's data (§2 notes): poll, resending the command now
            # and then.  The official driver waits 0.5 s before it checks (§3.9); a board that
            # is merely slow (or a loaded host) gets up to max(0.2 s, 20 timeouts).
            deadline = self.clock() + max(0.2, 20 * self.config.timeout)
            resend_every = max(0.02, 2 * self.config.timeout)
            last_sent = -math.inf
            while True:
                now = self.clock()
                if now - last_sent >= resend_every:
                    self._write_unanswered(qp.encode_activate(device_id, on))
                    last_sent = now
                    if not verify:
                        board.motors_on = bool(on)
                        return True
                time.sleep(0.002)
                try:
                    if self.get_activate(device_id) == bool(on):
                        return True
                except (DeviceTimeoutError, ProtocolError):
                    pass
                if self.clock() > deadline:
                    return False

    def set_inputs(self, device_id: int, motor1: float, motor2: float) -> None:
        """
        Set the two motor references [rad] (CMD_SET_INPUTS, or _ACK with ``use_ack``).

        Parameters
        ----------
        device_id : int
            Board ID.
        motor1, motor2 : float
            References [rad], clamped to ``motor_limits`` by the board's codec.

        """
        with self.lock:
            board = self._board(device_id)
            if not board.verified:
                raise ProtocolError(f'board {device_id}: no motor references before its '
                                    'identity is verified after the port was reopened')
            t1, t2, _ = board.codec.reference_ticks(motor1, motor2)
            if self.config.use_ack:
                self._transact(board, qp.encode_set_inputs_ack(device_id, t1, t2),
                               qp.Command.SET_INPUTS_ACK, _LEN_SET_INPUTS_ACK)
            else:
                self._write_unanswered(qp.encode_set_inputs(device_id, t1, t2))

    def get_measurements(self, device_id: int) -> npt.NDArray[np.float64]:
        """Return motor 1, motor 2 and shaft positions [rad], shape (3,) (CMD 132)."""
        with self.lock:
            board = self._board(device_id)
            frame = self._transact(board, qp.encode_get_measurements(device_id),
                                   qp.Command.GET_MEASUREMENTS, _LEN_MEASUREMENTS)
            ticks = self._decode(board, qp.decode_measurements, frame)
            return np.asarray(board.codec.positions(ticks))

    def get_currents(self, device_id: int) -> npt.NDArray[np.float64]:
        """Return the two motor currents [A], shape (2,) (CMD 133)."""
        with self.lock:
            board = self._board(device_id)
            frame = self._transact(board, qp.encode_get_currents(device_id),
                                   qp.Command.GET_CURRENTS, _LEN_CURRENTS)
            milliamps = self._decode(board, qp.decode_currents, frame)
            return np.asarray(board.codec.currents(milliamps))

    def get_currents_and_measurements(self, device_id: int
                                      ) -> tuple[npt.NDArray[np.float64],
                                                 npt.NDArray[np.float64]]:
        """Return (positions [rad] shape (3,), currents [A] shape (2,)) from CMD 134 (§8.1)."""
        with self.lock:
            board = self._board(device_id)
            frame = self._transact(board, qp.encode_get_curr_and_meas(device_id),
                                   qp.Command.GET_CURR_AND_MEAS, _LEN_CURR_AND_MEAS)
            c1, c2, p1, p2, p3 = self._decode(board, qp.decode_curr_and_meas, frame)
            return (np.asarray(board.codec.positions((p1, p2, p3))),
                    np.asarray(board.codec.currents((c1, c2))))

    @staticmethod
    def _decode(board: BoardStatus, decoder: Callable[[Frame], tuple], frame: Frame) -> tuple:
        try:
            return decoder(frame)
        except ProtocolError:
            board.counters.malformed += 1
            raise

    def set_watchdog(self, device_id: int) -> None:
        """
        Set the board's firmware watchdog to ``config.watchdog`` (CMD_SET_WATCHDOG, §3.7).

        The firmware switches the motors off when no byte arrives for that long, so a crashed
        host leaves no motor powered; 0 disables it.  Unanswered, so a silent board is sent it
        too; the worker re-sends it whenever the board answers again (a late or power-cycled
        board).
        """
        with self.lock:
            board = self._board(device_id)
            self._write_unanswered(qp.encode_set_watchdog(device_id,
                                                          self.config.watchdog_centiseconds))
            board.watchdog = self.config.watchdog

    def _read_unframed(self, request: bytes) -> bytes:
        # Long replies (get-info text, §1.5/§4.3; the parameter list with its wrong LEN byte)
        # are read until silence, as qbAPI and API7 do; 20 ms of silence is ample at 2 Mbaud.
        self._write_unanswered(request)
        try:
            data = self.transport.read_until_silence(
                silence=max(0.02, 2 * self.config.timeout),
                first_timeout=max(0.2, 10 * self.config.timeout))
        except TransportError as error:
            self._lost(error)
            raise
        self._dirty = True
        return data

    def get_info(self, device_id: int) -> str:
        """
        Return the board's get-info text (CMD_GET_INFO, unframed ASCII, §4.3).

        Parameters
        ----------
        device_id : int
            Board ID.

        """
        with self.lock:
            board = self._board(device_id)
            board.counters.requests += 1
            for attempt in range(self.config.attempts):
                if attempt:
                    board.counters.retries += 1
                data = self._read_unframed(qp.encode_get_info(device_id))
                if data:
                    text = data.decode('ascii', errors='replace')
                    if 'ID:' in text or 'Firmware' in text:
                        self._replied(board)
                        info = qp.parse_info(text)
                        board.firmware_version = info.firmware_version
                        board.max_stiffness = board.codec.max_stiffness(info.max_stiffness)
                        return text
                    board.counters.malformed += 1
                else:
                    board.counters.timeouts += 1
            self._failed(board)
            raise DeviceTimeoutError(f'board {device_id} sent no info text')

    def get_param_list(self, device_id: int) -> qp.ParamList:
        """
        Read the board's parameter list (CMD_GET_PARAM_LIST index 0, §4.1).

        Also stores the board's codec (its resolutions) and the position limits [rad] in
        ``boards[device_id]``.
        """
        with self.lock:
            board = self._board(device_id)
            board.counters.requests += 1
            for attempt in range(self.config.attempts):
                if attempt:
                    board.counters.retries += 1
                data = self._read_unframed(qp.encode_get_param_list(device_id))
                if not data:
                    board.counters.timeouts += 1
                    continue
                try:
                    params = qp.decode_param_list(data)
                    if params.device_id != device_id:
                        raise ProtocolError(f'parameter list from ID {params.device_id}')
                    codec = qp.BoardCodec.from_param_list(params, self.config.motor_limits)
                    limits = params.position_limits
                except ProtocolError:
                    board.counters.malformed += 1
                    continue
                self._replied(board)
                board.param_values = tuple((index, tuple(entry.values))
                                           for index, entry in sorted(params.entries.items()))
                board.codec = codec
                board.position_limits = codec.position_limits(limits)
                return params
            self._failed(board)
            raise DeviceTimeoutError(f'board {device_id} sent no parameter list')

    def read_board_config(self, device_id: int) -> BoardStatus:
        """
        Read the parameter list and the info text of a board, verify it, return its status.

        The resolutions must be known before any tick is converted (§3.1), so the driver calls
        this for every board when it configures.  The first call records the board's
        ``identity``; a later one (after a reopen) sets ``verified`` only if the board reads
        back the same, else ``identity_error`` says what differs and motor references stay
        blocked.
        """
        with self.lock:
            board = self.boards[device_id]
            params = self.get_param_list(device_id)
            self.get_info(device_id)
            identity = (params.device_id, board.param_values, board.firmware_version,
                        board.max_stiffness)
            if board.identity is None:
                board.identity = identity
            if identity == board.identity:
                board.verified = True
                board.identity_error = None
            else:
                board.verified = False
                names = ('ID', 'parameters', 'firmware', 'maximum stiffness')
                differs = [name for name, now, then in zip(names, identity, board.identity)
                           if now != then]
                board.identity_error = (
                    f'board {device_id} is not the board configured: its {", ".join(differs)} '
                    f'differ (firmware now {board.firmware_version!r}, was '
                    f'{board.identity[2]!r}); its motors stay off, cleanup and configure to '
                    'accept it')
            return board

    # ----------------------------------------------------------------------- the cycle

    def cycle(self, commands: npt.ArrayLike | None = None) -> CycleResult:
        """
        Read every board's positions (and currents), then send its motor references.

        The reads go board by board (replies must not collide on the bus, §2 notes).  The
        unanswered SET_INPUTS frames of all boards then leave in one write that nothing waits
        for: their wire time (50 us per board at 2 Mbaud) passes while the loop waits for its
        next slot, instead of delaying the first read request queued behind them.  With
        ``use_ack`` each board's SET_INPUTS_ACK is a round trip before its read, as before.  A
        board that stopped answering is probed once per reconnect period only.  A lost port is
        reopened at most once per reconnect period; the result then says ``port_open=False``.
        Never raises for board or port trouble.

        Parameters
        ----------
        commands : array_like, shape (n_boards, 2), optional
            Motor 1 and motor 2 references [rad]; a row with NaN sends nothing to that board,
            nor does a board not ``verified`` since a reopen;
            None sends no references at all.

        """
        with self.lock:
            t0 = self.clock()
            n = len(self.device_ids)
            # Python lists, not arrays: per-element numpy stores cost more than the reads' own
            # bookkeeping, and every microsecond here delays the next board's request.
            pos_ticks: list[tuple[int, int, int] | None] = [None] * n
            cur_ma: list[tuple[int, int] | None] = [None] * n
            if not self.ensure_open():
                return self._result(t0, pos_ticks, cur_ma, False)
            try:
                rows = self._encode_commands(commands)
                batch = b''.join(rows) if rows and not self.config.use_ack else b''
                for k, device_id in enumerate(self.device_ids):
                    board = self.boards[device_id]
                    attempts = None
                    if board.silent:
                        if t0 < board.next_probe:
                            continue
                        board.next_probe = t0 + self.config.reconnect_period
                        attempts = 1
                    try:
                        if self.config.use_ack and rows and rows[k]:
                            self._transact(board, rows[k], qp.Command.SET_INPUTS_ACK,
                                           _LEN_SET_INPUTS_ACK, attempts)
                        if self.config.combined_read:
                            frame = self._transact(board, self._req_both[k],
                                                   qp.Command.GET_CURR_AND_MEAS,
                                                   _LEN_CURR_AND_MEAS, attempts)
                            c1, c2, p1, p2, p3 = self._decode(board, qp.decode_curr_and_meas,
                                                              frame)
                            pos_ticks[k] = (p1, p2, p3)
                            cur_ma[k] = (c1, c2)
                        else:
                            frame = self._transact(board, self._req_meas[k],
                                                   qp.Command.GET_MEASUREMENTS,
                                                   _LEN_MEASUREMENTS, attempts)
                            pos_ticks[k] = self._decode(board, qp.decode_measurements, frame)
                            if self.config.read_currents:
                                frame = self._transact(board, self._req_curr[k],
                                                       qp.Command.GET_CURRENTS,
                                                       _LEN_CURRENTS, attempts)
                                cur_ma[k] = self._decode(board, qp.decode_currents, frame)
                    except (DeviceTimeoutError, ProtocolError):
                        self._dirty = True
                if batch:
                    self._write_unanswered(batch)
            except TransportError:
                return self._result(t0, pos_ticks, cur_ma, False)
            return self._result(t0, pos_ticks, cur_ma, True)

    def _encode_commands(self, commands: npt.ArrayLike | None) -> list[bytes] | None:
        if commands is None:
            return None
        n = len(self.device_ids)
        refs = commands.tolist() if isinstance(commands, np.ndarray) else commands
        if len(refs) != n or any(len(row) != 2 for row in refs):
            raise ValueError(f'commands must have shape ({n}, 2), got {np.shape(commands)}')
        encode = qp.encode_set_inputs_ack if self.config.use_ack else qp.encode_set_inputs
        rows = []
        # Scalar codec calls: for a few boards they are several times cheaper than numpy's
        # per-call overhead on (n, 2) arrays, and this runs every cycle.
        for k, (motor1, motor2) in enumerate(refs):
            motor1, motor2 = float(motor1), float(motor2)
            board = self.boards[self.device_ids[k]]
            if not (board.verified and math.isfinite(motor1) and math.isfinite(motor2)):
                rows.append(b'')
                continue
            ticks1, ticks2, _ = board.codec.reference_ticks(motor1, motor2)
            rows.append(encode(self.device_ids[k], ticks1, ticks2))
        return rows

    def _result(self, t0: float, pos_ticks: list[tuple[int, int, int] | None],
                cur_ma: list[tuple[int, int] | None], port_open: bool) -> CycleResult:
        positions = []
        currents = []
        for device_id, ticks, milliamps in zip(self.device_ids, pos_ticks, cur_ma):
            codec = self.boards[device_id].codec
            positions.append(_NAN3 if ticks is None else codec.positions(ticks))
            currents.append(_NAN2 if milliamps is None else codec.currents(milliamps))
        ok = np.fromiter((ticks is not None for ticks in pos_ticks), dtype=bool,
                         count=len(pos_ticks))
        recovered = tuple(sorted(set(self._recovered)))
        self._recovered.clear()
        return CycleResult(t0, np.array(positions, dtype=np.float64),
                           np.array(currents, dtype=np.float64), ok, port_open, recovered,
                           self.clock() - t0)

    def forget_recovered(self) -> None:
        """Drop pending 'answers again' reports (after the first contact at configure)."""
        with self.lock:
            self._recovered.clear()

    def counters(self) -> dict[int, dict[str, int]]:
        """Return a snapshot of every board's counters, by ID."""
        with self.lock:
            return {i: b.counters.as_dict() for i, b in self.boards.items()}
