"""
Simulated qbmove boards on pseudo-terminals, with real-time physics and fault injection.

A ``PtyBus`` owns any number of ``PtyPort``s; each port is one pseudo-terminal (``os.openpty``)
with one or more ``QbmoveBoard``s on it (a chain of boards with distinct IDs, like an RS-485
bus behind one FTDI).  A host opens ``port.path`` exactly like a USB serial port, e.g.
``serial.Serial(port.path, 2_000_000, timeout=0.01)``.

- ``port.path`` is a stable symlink to the current ``/dev/pts/N``, so ``unplug()`` (close the
  pty: the host's reads fail as on a USB disconnect; the symlink disappears) and ``replug()`` (a
  new pty, the same symlink path) happen "at the same port path".
- The simulator keeps its own slave fd open, sets the line raw, and clears TIOCEXCL (TIOCNXCL)
  whenever the last client closes (watched with inotify), because the official client opens
  with TIOCEXCL and the flag outlives it on a pty (qbmove-protocol.md §12).  Like a USB tty it
  also discards the replies nobody read when the last client closes and when a client opens
  after none was open (counted in ``PortStats.output_discards``).
- The reader reads the line speed the client set on the pty (termios) with every request; a
  board whose ``baudrate`` (2 Mbaud by default) differs does not hear it and stays silent
  (``PortStats.bytes_wrong_speed``), as a UART at another speed would.
- One reader thread per port feeds received bytes to every board on the port (each board runs
  the firmware's receive state machine) and writes their replies, in the order of the requests.
  It never waits for the physics: it takes no lock (a board serves its UART between the phases
  of its control cycle, as the firmware does, and answers from the snapshot the previous cycle
  published), ``start`` lowers Python's GIL switch interval (``switch_interval``) so no
  other thread holds the interpreter for long while a request waits, and while a request is
  served the physics waits between boards (``PtyPort.serving``) instead of taking the GIL back
  at each of the reader's system calls.  qbAPI gives a reply 4 ms
  (§12); ``bench/sim_latency.py`` measures the reply latency against a minimal responder.
- Bus collisions: boards that answer the same request (broadcast ID 0, ``? CR LF`` with several
  boards on the port) transmit at once on RS-485, and every overlapping byte arrives garbled
  (``PortStats.collisions``); on by default, ``collisions=False`` (or ``port.collisions``)
  sends the replies back to back instead.  A driver that addresses one ID at a time (as
  ``vsa_ros.io.qbmove_bus``) never causes one.
- One physics thread steps every board at the firmware's 1 kHz in real time; when it falls
  behind (loaded machine) it catches up in whole 1 ms cycles, at most ``max_catchup`` per
  wake-up, and counts the cycles it had to skip beyond that in ``PtyBus.skipped_cycles`` and
  each port's ``PortStats.cycles_skipped``; ``PtyBus.lag`` / ``max_lag`` (and
  ``PortStats.max_lag``) say how far simulated time was behind wall time [s].  Simulated time
  never falls behind silently: ``vsa_sim`` reports both on ``/diagnostics``.
- ``FaultConfig`` (per port, changeable at run time): byte corruption rate in both directions
  (seeded), dropped replies, added reply latency; ``pace=True`` delays bytes as the wire would
  at the line speed (5 us per byte at 2 Mbaud, §3.10), which a pty does not do by itself.

Use as a context manager (``with PtyBus(...) as bus:``) or ``start()``/``stop()``; ``stop`` joins
all threads and closes every fd it opened.

Public API: ``FaultConfig``, ``PortStats``, ``PtyPort`` (``path``, ``device_path``, ``boards``,
``board(id)``, ``faults``, ``stats``, ``last_error``, ``unplug``, ``replug``, ``plugged``,
``line_speed``, ``lock``), ``PtyBus``
(``add_port``, ``ports``, ``port``, ``boards``, ``start``, ``stop``, ``skipped_cycles``,
``cycles``, ``lag``, ``max_lag``), ``BYTE_TIME_2MBAUD``.
"""

from __future__ import annotations

import ctypes
import dataclasses
import errno
import fcntl
import math
import os
import random
import select
import shutil
import struct
import sys
import tempfile
import termios
import threading
import time
import tty
from typing import Iterable, Sequence

from vsa_ros.io.thread_timing import check_cpu_affinity, pin_current_thread, reduce_timer_slack
from vsa_ros.sim.qbmove_board import BoardConfig, CYCLE_TIME, QbmoveBoard

__all__ = ['BYTE_TIME_2MBAUD', 'FaultConfig', 'PortStats', 'PtyBus', 'PtyPort']

#: Wire time of one byte at 2 Mbaud, 8N1 (10 bits) [s].
BYTE_TIME_2MBAUD = 10 / 2_000_000

_IN_OPEN = 0x20
# Linux TCGETS2 (struct termios2): the line's speed in baud even when set with BOTHER, which
# tcgetattr only reports as the BOTHER flag.
_TCGETS2 = 0x802C542A
_TERMIOS2 = struct.Struct('4I B 19B 2I')
_SPEED_OF_CONSTANT = {getattr(termios, name): int(name[1:]) for name in dir(termios)
                      if name.startswith('B') and name[1:].isdigit()}
_IN_CLOSE_WRITE = 0x08
_IN_CLOSE_NOWRITE = 0x10


@dataclasses.dataclass
class FaultConfig:
    """
    Fault injection of one port; fields may be changed while running.

    Attributes
    ----------
    corruption_rate : float
        Probability per byte (0..1) that a byte is replaced by a different random byte.
    corrupt_requests : bool
        Also corrupt host-to-board bytes (the wire is noisy both ways).
    drop_rate : float
        Probability (0..1) that a reply (one frame, ACK or info text) is not sent at all.
    latency : float
        Extra delay [s] before each reply is written (USB/FTDI latency).
    seed : int
        Seed of the fault generator (reproducible statistics).

    """

    corruption_rate: float = 0.0
    corrupt_requests: bool = True
    drop_rate: float = 0.0
    latency: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ('corruption_rate', 'drop_rate'):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f'{name} must be in [0, 1], got {value}')
        if not 0.0 <= self.latency < 10.0:
            raise ValueError(f'latency must be in [0, 10) s, got {self.latency}')


@dataclasses.dataclass
class PortStats:
    """
    Counters of one port (bytes in = from the host).

    ``collisions`` counts replies of several boards to one request that overlapped on the bus
    (``bytes_collided`` the garbled bytes); ``cycles_skipped`` the 1 ms cycles of this port's
    boards given up because the physics fell too far behind wall time, and ``max_lag`` [s] the
    largest lag of simulated behind wall time seen (both also on ``PtyBus``).
    ``max_serve_time`` [s] is the longest time the reader took from taking up bytes it was
    woken for to writing the first reply they caused (its own work, GIL waits included, the
    wake-up before it not), ``slow_serves`` how many took over 1 ms (issue 13's budget for a
    reply); neither counts on a paced port or with injected latency (deliberate delays).
    """

    bytes_in: int = 0
    bytes_out: int = 0
    replies: int = 0
    replies_dropped: int = 0
    bytes_corrupted_in: int = 0
    bytes_corrupted_out: int = 0
    bytes_overflowed: int = 0
    collisions: int = 0
    bytes_collided: int = 0
    cycles_skipped: int = 0
    max_lag: float = 0.0
    clients_closed: int = 0
    output_discards: int = 0
    bytes_wrong_speed: int = 0
    max_serve_time: float = 0.0
    slow_serves: int = 0
    errors: int = 0


class _Inotify:
    """Minimal inotify (ctypes) to see clients open and close the pty slave."""

    def __init__(self) -> None:
        self._libc = ctypes.CDLL(None, use_errno=True)
        self.fd = self._libc.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        if self.fd < 0:
            raise OSError(ctypes.get_errno(), 'inotify_init1 failed')
        self._wd = -1

    def watch(self, path: str) -> None:
        if self._wd >= 0:
            self._libc.inotify_rm_watch(self.fd, self._wd)
        self._wd = self._libc.inotify_add_watch(
            self.fd, os.fsencode(path), _IN_OPEN | _IN_CLOSE_WRITE | _IN_CLOSE_NOWRITE)

    def read_events(self) -> list[int]:
        masks = []
        try:
            data = os.read(self.fd, 4096)
        except BlockingIOError:
            return masks
        offset = 0
        while offset + 16 <= len(data):
            _wd, mask, _cookie, length = struct.unpack_from('iIII', data, offset)
            masks.append(mask)
            offset += 16 + length
        return masks

    def close(self) -> None:
        os.close(self.fd)


class PtyPort:
    """
    One pseudo-terminal carrying one or more simulated boards.

    Created by ``PtyBus.add_port``; not meant to be built directly.

    Attributes
    ----------
    path : str
        Stable symlink path the host opens.
    boards : list of QbmoveBoard
        The boards on this port, in bus order.
    faults : FaultConfig
        Fault injection, changeable at run time.
    stats : PortStats
        Counters.
    lock : threading.Lock
        Held while the boards are stepped; hold it to inspect or change the boards' physics
        consistently.  The reader does not take it (replies never wait for the physics).
    collisions : bool
        Garble overlapping replies of several boards (see the module docstring).

    """

    def __init__(self, boards: Sequence[QbmoveBoard], path: str, pace: bool,
                 faults: FaultConfig, cpus: tuple[int, ...] = (),
                 collisions: bool = True) -> None:
        ids = [b.device_id for b in boards]
        if len(set(ids)) != len(ids):
            raise ValueError(f'boards on one port must have distinct IDs, got {ids}')
        self.boards = list(boards)
        self.path = path
        self.pace = pace
        self.faults = faults
        #: Garble replies of several boards to one request (see ``PtyBus``); may be changed.
        self.collisions = collisions
        self._cpus = cpus
        self.stats = PortStats()
        #: The last exception raised while serving bytes or stepping (None if none).
        self.last_error: BaseException | None = None
        self.lock = threading.Lock()
        #: Cleared while the reader serves a request (the physics waits between boards).
        self.serving = threading.Event()
        self.serving.set()
        #: The ``serving`` events of every port of the bus (shared list, set by ``PtyBus``).
        self.all_serving = [self.serving]
        self._rng = random.Random(faults.seed)
        self._master = -1
        self._slave = -1
        self.device_path = ''
        self._plugged = False
        self._unplug_requested = threading.Event()
        self._unplug_done = threading.Event()
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._inotify: _Inotify | None
        try:
            self._inotify = _Inotify()
        except OSError:
            self._inotify = None   # no TIOCNXCL-on-close; clients still work as root
        self._open_clients = 0
        self._rx_free = 0.0
        self._thread: threading.Thread | None = None
        self._open_pty()

    # ------------------------------------------------------------------ pty handling

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        # Raw line: no echo, no CR/LF translation, 8 bits, whatever the client sets later.
        tty.setraw(slave)
        attrs = termios.tcgetattr(slave)
        attrs[4] = attrs[5] = termios.B2000000
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.device_path = os.ttyname(slave)
        self._open_clients = 0
        if self._inotify is not None:
            self._inotify.watch(self.device_path)
        # Atomically (re)point the stable symlink.
        tmp = f'{self.path}.{os.getpid()}.tmp'
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(self.device_path, tmp)
        os.replace(tmp, self.path)
        self._plugged = True

    def _close_pty(self) -> None:
        if os.path.lexists(self.path) and os.path.islink(self.path):
            os.unlink(self.path)
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1
        self._plugged = False

    @property
    def plugged(self) -> bool:
        """Return False between ``unplug()`` and ``replug()``."""
        return self._plugged

    def unplug(self, timeout: float = 2.0) -> None:
        """
        Disconnect: close the pty (the host sees EIO/hang-up) and remove the symlink.

        Parameters
        ----------
        timeout : float
            Longest wait [s] for the reader thread to let go of the pty.

        """
        if not self._plugged:
            return
        if self._thread is None or not self._thread.is_alive():
            with self.lock:
                self._close_pty()
            return
        self._unplug_done.clear()
        self._unplug_requested.set()
        self._wake()
        if not self._unplug_done.wait(timeout):
            raise TimeoutError('the port reader did not release the pty')

    def replug(self) -> None:
        """Connect again: a new pty behind the same ``path``; the boards keep their state."""
        if self._plugged:
            return
        with self.lock:
            self._open_pty()
        self._wake()

    def board(self, device_id: int) -> QbmoveBoard:
        """Return the board that listens to ``device_id``."""
        for board in self.boards:
            if board.device_id == device_id:
                return board
        raise KeyError(f'no board with ID {device_id} on {self.path}')

    # ------------------------------------------------------------------- threads

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b'x')
        except BlockingIOError:
            pass

    def _start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=f'pty-{self.path}', daemon=True)
        self._thread.start()

    def _halt(self) -> None:
        self._stop.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _close(self) -> None:
        with self.lock:
            if self._plugged:
                self._close_pty()
        for fd in (self._wake_r, self._wake_w):
            os.close(fd)
        if self._inotify is not None:
            self._inotify.close()

    def _run(self) -> None:
        reduce_timer_slack()     # pacing at 5 us per byte
        pin_current_thread(self._cpus)
        while not self._stop.is_set():
            if self._unplug_requested.is_set():
                with self.lock:
                    self._close_pty()
                self._unplug_requested.clear()
                self._unplug_done.set()
            if not self._plugged:
                select.select([self._wake_r], [], [], 0.05)
                self._drain_wake()
                continue
            fds = [self._master, self._wake_r]
            if self._inotify is not None:
                fds.append(self._inotify.fd)
            try:
                readable, _, _ = select.select(fds, [], [], 0.05)
            except OSError:
                continue
            if self._wake_r in readable:
                self._drain_wake()
            if self._inotify is not None and self._inotify.fd in readable:
                self._client_events()
            if self._master in readable and not self._unplug_requested.is_set():
                # Hold the physics back between boards while this request is served.
                self.serving.clear()
                try:
                    self._read_and_serve()
                finally:
                    self.serving.set()

    def _read_and_serve(self) -> None:
        t_woken = time.perf_counter()
        if self._inotify is not None:
            # A client's open precedes its first request: see it first, so its
            # discard of stale output cannot come after the reply to that request.
            self._client_events()
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            if exc.errno == errno.EIO:
                time.sleep(0.01)
                return
            raise
        if data:
            try:
                self._serve(data, time.perf_counter(), t_woken)
            except Exception as exc:    # noqa: B902 - a bug must not kill the port
                self.stats.errors += 1
                self.last_error = exc

    def _drain_wake(self) -> None:
        try:
            while os.read(self._wake_r, 512):
                pass
        except BlockingIOError:
            pass

    def _client_events(self) -> None:
        for mask in self._inotify.read_events():  # type: ignore[union-attr]
            if mask & _IN_OPEN:
                if self._open_clients == 0:
                    # A reply written after the last close (or just before it) would otherwise
                    # wait in the pty for the next client, which reads it as its own answer.
                    self._discard_output()
                self._open_clients += 1
            if mask & (_IN_CLOSE_WRITE | _IN_CLOSE_NOWRITE):
                self._open_clients = max(0, self._open_clients - 1)
                self.stats.clients_closed += 1
                if self._open_clients == 0 and self._slave >= 0:
                    # The client's TIOCEXCL would lock the next non-root open out (§12).
                    try:
                        fcntl.ioctl(self._slave, termios.TIOCNXCL)
                    except OSError:
                        pass
                    # A USB tty discards its buffers when the last user closes it.
                    self._discard_output()

    def _discard_output(self) -> None:
        # Bytes the boards wrote that no client read: the slave's input queue.
        if self._slave >= 0:
            try:
                termios.tcflush(self._slave, termios.TCIFLUSH)
            except termios.error:
                return
            self.stats.output_discards += 1

    def _corrupt(self, data: bytes, inbound: bool) -> bytes:
        rate = self.faults.corruption_rate
        if rate <= 0.0 or (inbound and not self.faults.corrupt_requests):
            return data
        rng = self._rng
        out = bytearray(data)
        hits = 0
        for i in range(len(out)):
            if rng.random() < rate:
                out[i] ^= rng.randrange(1, 256)
                hits += 1
        if inbound:
            self.stats.bytes_corrupted_in += hits
        else:
            self.stats.bytes_corrupted_out += hits
        return bytes(out)

    def line_speed(self) -> int:
        """Return the line speed [baud] the client set on the pty (0 if unknown)."""
        try:
            fields = _TERMIOS2.unpack(fcntl.ioctl(self._slave, _TCGETS2, bytes(_TERMIOS2.size)))
            return int(fields[-2])
        except OSError:
            pass
        try:
            return _SPEED_OF_CONSTANT.get(termios.tcgetattr(self._slave)[4], 0)
        except termios.error:
            return 0

    def _serve(self, data: bytes, t_arrival: float, t_woken: float) -> None:
        self.stats.bytes_in += len(data)
        # A UART at another speed than the client's sees framing errors, not frames: the
        # boards that do not match stay silent (qbadmin -P at 460800 finds no 2 Mbaud board).
        speed = self.line_speed()
        listeners = [board for board in self.boards if board.baudrate == speed]
        if not listeners:
            self.stats.bytes_wrong_speed += len(data)
            return
        data = self._corrupt(data, inbound=True)
        if self.pace:
            # The request occupies the wire for len * 5 us; the board answers when its last
            # byte is in.  Requests without a reply need no wait at all.
            byte_time = 10.0 / speed       # 8N1
            rx_done = max(t_arrival, self._rx_free) + len(data) * byte_time
            self._rx_free = rx_done
        # No lock: the physics thread never delays a reply (see the module docstring).
        placed: list[tuple[int, int, bytes]] = []
        for order, board in enumerate(listeners):
            placed += [(index, order, reply) for index, reply in board.receive_placed(data)]
        # In the order the requests came, the bus order among replies to the same request.
        placed.sort()
        replies = self._transmissions(placed)
        timed = not self.pace and self.faults.latency <= 0
        for reply in replies:
            self.stats.replies += 1
            if self.faults.drop_rate > 0 and self._rng.random() < self.faults.drop_rate:
                self.stats.replies_dropped += 1
                continue
            if self.faults.latency > 0:
                self.serving.set()      # the physics need not wait out an injected latency
                time.sleep(self.faults.latency)
                self.serving.clear()
            if self.pace:
                # One sleep per reply, to when its last byte would have left the board.  The
                # board starts sending as soon as the request is in (§3.10: a GET_MEASUREMENTS
                # round trip is 90 us of wire), so this process's own time spent parsing and
                # answering falls inside the reply's wire time instead of adding to it.
                tx_done = self._rx_free + len(reply) * byte_time
                self._rx_free = tx_done     # half duplex: RS-485 carries one direction at once
                _sleep_until(tx_done)
            reply = self._corrupt(reply, inbound=False)
            if timed:
                timed = False       # the first reply of these bytes only
                serve_time = time.perf_counter() - t_woken
                self.stats.max_serve_time = max(self.stats.max_serve_time, serve_time)
                self.stats.slow_serves += serve_time > _SLOW_SERVE
            self._send(reply)

    def _transmissions(self, placed: list[tuple[int, int, bytes]]) -> list[bytes]:
        # Boards that answer the same request (broadcast ID 0, ``? CR LF`` to a chain) start
        # sending at the same moment on the one RS-485 pair.  Their UARTs are never bit-aligned
        # (a few us apart is several bits at 2 Mbaud) [I], so every byte sent by two or more
        # boards at once arrives garbled: modelled as a random byte (the fault generator's), the
        # tail only the longest reply covers intact.
        out: list[bytes] = []
        i = 0
        while i < len(placed):
            j = i + 1
            while j < len(placed) and placed[j][0] == placed[i][0]:
                j += 1
            group = [reply for _, _, reply in placed[i:j]]
            if len(group) == 1 or not self.collisions:
                out += group
            else:
                lengths = sorted((len(r) for r in group), reverse=True)
                overlap = lengths[1]
                longest = max(group, key=len)
                garbled = bytes(self._rng.randrange(256) for _ in range(overlap))
                out.append(garbled + longest[overlap:])
                self.stats.collisions += 1
                self.stats.bytes_collided += overlap
            i = j
        return out

    def _send(self, data: bytes) -> None:
        view = memoryview(data)
        while view and self._master >= 0:
            try:
                written = os.write(self._master, view)
            except BlockingIOError:
                # Nobody reads the slave and its buffer is full: the bytes are lost.
                self.stats.bytes_overflowed += len(view)
                return
            except OSError as exc:
                if exc.errno == errno.EIO:
                    return
                raise
            self.stats.bytes_out += written
            view = view[written:]

    # ------------------------------------------------------------------- stepping

    def _cycle(self) -> None:
        with self.lock:
            for board in self.boards:
                # A request being served goes first: the physics, which holds the GIL for a
                # board's cycle at a time, would otherwise take it back from the reader at each
                # of its system calls (bounded: a stuck reader cannot stop the physics).
                for serving in self.all_serving:
                    serving.wait(_YIELD_LIMIT)
                try:
                    board.cycle()
                except Exception as exc:        # noqa: B902 - keep the other boards running
                    self.stats.errors += 1
                    self.last_error = exc


# A reader's own time [s] to the first reply beyond which it counts a slow serve (issue 13).
_SLOW_SERVE = 1.0e-3

# Longest wait [s] of the physics for a reader serving a request, per board cycle.
_YIELD_LIMIT = 0.002

# A sleep on this VM wakes about 30 us late even with 1 us of timer slack, a third of a
# GET_MEASUREMENTS round trip; the last stretch of a pacing wait is spun instead.
_SPIN_TIME = 150e-6


def _sleep_until(deadline: float) -> None:
    delay = deadline - time.perf_counter()
    if delay > _SPIN_TIME:
        time.sleep(delay - _SPIN_TIME)
    while time.perf_counter() < deadline:
        pass


class PtyBus:
    """
    Simulated boards on pseudo-terminals, stepped in real time.

    Parameters
    ----------
    ports : sequence of sequences of BoardConfig or QbmoveBoard, optional
        One entry per port, each listing the boards on it; more can be added with
        ``add_port`` before or after ``start``.
    link_dir : str, optional
        Directory for the stable symlinks (``<link_dir>/qbmove<N>``); default a private
        temporary directory removed by ``stop``.
    pace : bool
        Pace bytes at 2 Mbaud on every port.
    faults : FaultConfig, optional
        Template for every port's faults (each port gets its own copy).
    max_catchup : int
        Most 1 ms cycles run per physics wake-up when behind (beyond: skipped, counted).
    reader_cpus, physics_cpus : sequence of int
        CPUs to pin the port reader threads and the physics thread to (empty: not pinned).
        A reader on the same CPU as the host's bus thread saves a cross-CPU wake-up per
        request and per reply (``bench/driver_rate.py --pin``).
    collisions : bool
        Garble the replies of several boards of one port to the same request (broadcast ID 0,
        ``? CR LF``), as overlapping RS-485 transmissions do (default); False sends them back
        to back, clean.
    switch_interval : float
        Longest time [s] a thread of this process holds the GIL while a port reader waits for
        it: ``start`` lowers ``sys.setswitchinterval`` to it (never raises it).  Python's 5 ms
        default would let the physics or any other thread delay a reply past qbAPI's 4 ms.

    Examples
    --------
    >>> with PtyBus([[BoardConfig(device_id=1), BoardConfig(device_id=2)]]) as bus:
    ...     path = bus.ports[0].path     # open it with pyserial at 2 000 000 baud

    """

    def __init__(self, ports: Iterable[Sequence[BoardConfig | QbmoveBoard]] = (),
                 link_dir: str | None = None, pace: bool = False,
                 faults: FaultConfig | None = None, max_catchup: int = 100,
                 reader_cpus: Sequence[int] = (), physics_cpus: Sequence[int] = (),
                 collisions: bool = True, switch_interval: float = 2.0e-4) -> None:
        if max_catchup < 1:
            raise ValueError(f'max_catchup must be >= 1, got {max_catchup}')
        if not (math.isfinite(switch_interval) and 1e-6 <= switch_interval <= 0.1):
            raise ValueError(f'switch_interval must be in [1e-6, 0.1] s, got {switch_interval}')
        self.collisions = collisions
        self.switch_interval = switch_interval
        self._reader_cpus = check_cpu_affinity(reader_cpus)
        self._physics_cpus = check_cpu_affinity(physics_cpus)
        self._own_dir = link_dir is None
        self.link_dir = tempfile.mkdtemp(prefix='vsa_qbmove_') if link_dir is None else link_dir
        os.makedirs(self.link_dir, exist_ok=True)
        self.pace = pace
        self._fault_template = faults if faults is not None else FaultConfig()
        self.max_catchup = max_catchup
        self.ports: list[PtyPort] = []
        self._all_serving: list[threading.Event] = []
        self.cycles = 0
        self.skipped_cycles = 0
        #: Simulated time behind wall time [s] at the physics thread's latest wake-up, and
        #: the largest such lag seen.
        self.lag = 0.0
        self.max_lag = 0.0
        self._running = False
        self._closed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ports_lock = threading.Lock()
        try:
            for boards in ports:
                self.add_port(boards)
        except BaseException:
            self.stop()
            raise

    def add_port(self, boards: Sequence[BoardConfig | QbmoveBoard], name: str | None = None,
                 pace: bool | None = None, faults: FaultConfig | None = None) -> PtyPort:
        """
        Create one more pty with the given boards.

        Parameters
        ----------
        boards : sequence of BoardConfig or QbmoveBoard
            Boards on this port (distinct IDs).
        name : str, optional
            Symlink name inside ``link_dir`` (default ``qbmove<N>``); an absolute path is used
            as given.
        pace : bool, optional
            Override the bus-wide pacing.
        faults : FaultConfig, optional
            This port's faults (default: a copy of the bus template, seeded per port).

        """
        if self._closed:
            raise RuntimeError('the bus is stopped')
        made = [b if isinstance(b, QbmoveBoard) else QbmoveBoard(b) for b in boards]
        if not made:
            raise ValueError('boards must list at least one board')
        index = len(self.ports)
        name = name or f'qbmove{index}'
        path = name if os.path.isabs(name) else os.path.join(self.link_dir, name)
        if faults is None:
            faults = dataclasses.replace(self._fault_template,
                                         seed=self._fault_template.seed + index)
        port = PtyPort(made, path, self.pace if pace is None else pace, faults,
                       self._reader_cpus, self.collisions)
        with self._ports_lock:
            self.ports.append(port)
            self._all_serving.append(port.serving)
            port.all_serving = self._all_serving
        if self._running:
            port._start()
        return port

    def port(self, index: int = 0) -> PtyPort:
        """Return port ``index``."""
        return self.ports[index]

    @property
    def boards(self) -> list[QbmoveBoard]:
        """Return all boards on all ports."""
        return [b for p in self.ports for b in p.boards]

    def start(self) -> PtyBus:
        """Start the reader threads and the 1 kHz physics thread."""
        if self._closed:
            raise RuntimeError('the bus is stopped')
        if self._running:
            return self
        self._running = True
        self._stop.clear()
        if sys.getswitchinterval() > self.switch_interval:
            sys.setswitchinterval(self.switch_interval)
        for port in self.ports:
            port._start()
        self._thread = threading.Thread(target=self._physics_loop, name='qbmove-physics',
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop every thread, close every pty and remove the symlinks (idempotent)."""
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for port in self.ports:
            port._halt()
            port._close()
        self._running = False
        self._closed = True
        if self._own_dir:
            shutil.rmtree(self.link_dir, ignore_errors=True)

    def __enter__(self) -> PtyBus:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _note_lag(self, lag: float) -> None:
        # Lag beyond the cycle in progress: what simulated time owes wall time.
        self.lag = lag
        if lag > self.max_lag:
            self.max_lag = lag
            with self._ports_lock:
                for port in self.ports:
                    port.stats.max_lag = max(port.stats.max_lag, lag)

    def _physics_loop(self) -> None:
        pin_current_thread(self._physics_cpus)
        t0 = time.perf_counter()
        done = 0
        while not self._stop.is_set():
            now = time.perf_counter()
            due = int((now - t0) / CYCLE_TIME) - done
            self._note_lag(max(0.0, now - t0 - done * CYCLE_TIME - CYCLE_TIME))
            if due <= 0:
                # Sleep to the next cycle boundary.
                time.sleep(max(0.0, t0 + (done + 1) * CYCLE_TIME - now))
                continue
            if due > self.max_catchup:
                # Too far behind (machine overloaded): give up real time for the excess.
                skipped = due - self.max_catchup
                self.skipped_cycles += skipped
                with self._ports_lock:
                    for port in self.ports:
                        port.stats.cycles_skipped += skipped
                t0 += skipped * CYCLE_TIME
                due = self.max_catchup
            with self._ports_lock:
                ports = list(self.ports)
            for _ in range(due):
                for port in ports:
                    port._cycle()
                done += 1
                self.cycles = done
                if due > 1:
                    # Catching up: hand the GIL to the port readers between cycles, or a
                    # burst of cycles would delay replies by up to the 5 ms switch interval.
                    time.sleep(0)
