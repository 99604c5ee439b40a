"""
The bus's real-time worker: ``QbmoveBus.cycle`` at a fixed rate in its own thread.

``BusWorker`` exchanges the latest motor references and measurements with its owner (the ROS
node, a benchmark) through a lock, switches motors on and off verified, and brings boards that
answer again back to their wanted state.  The transaction layer it drives is
``vsa_ros.io.qbmove_bus``.

Units: rad and A, as at the bus's interface.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
from typing import Callable, NamedTuple, Sequence

import numpy as np
import numpy.typing as npt

from vsa_ros.core.qbmove_model import ACTIVATION_LIMIT
from vsa_ros.core.qbmove_protocol import DeviceTimeoutError, ProtocolError
from vsa_ros.io.qbmove_bus import CycleResult, QbmoveBus, TransportError
from vsa_ros.io.thread_timing import pin_current_thread, reduce_timer_slack

__all__ = ['ACTIVATION_LIMIT', 'BusWorker', 'MotorFailure']

_log = logging.getLogger(__name__)


class MotorFailure(NamedTuple):
    """Why a board did not reach the requested motor state."""

    text: str
    #: True when the board refused (encoder beyond the activation limit), False when it did
    #: not answer or the port is gone.
    refused: bool


class BusWorker:
    """
    Runs ``QbmoveBus.cycle`` at a fixed rate in a thread; commands in, measurements out.

    The loop keeps absolute deadlines (start + k periods); a cycle that ends after the next
    deadline counts the slots it overran as missed and the schedule skips to the next free slot,
    so a stall never produces a burst of catch-up cycles.  Motors only get references while they
    are meant to be on; switching them on first sets the references to the measured motor
    positions, so nothing jumps (also after a replug or a board that comes back).

    Parameters
    ----------
    bus : QbmoveBus
        The bus (opened or not; the cycle opens it).  Its ``config`` gives the cycle period
        (1 / ``rate``) and ``cpu_affinity``, the CPUs the worker thread is pinned to (empty:
        wherever the kernel puts it).
    on_cycle : callable, optional
        Called in the worker thread after every cycle with the ``CycleResult``.
    on_event : callable, optional
        Called in the worker thread with (level, text) for things worth logging
        ('info', 'warn', 'error').

    """

    def __init__(self, bus: QbmoveBus,
                 on_cycle: Callable[[CycleResult], None] | None = None,
                 on_event: Callable[[str, str], None] | None = None) -> None:
        self.bus = bus
        self.config = bus.config
        self.on_cycle = on_cycle
        self.on_event = on_event
        n = len(bus.device_ids)
        self._lock = threading.Lock()
        self._commands = np.full((n, 2), np.nan)
        self._want_on = np.zeros(n, dtype=bool)
        self._latest: CycleResult | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        #: Cycles run, slots missed (overrun), cycles where a board gave no positions.
        self.cycles = 0
        self.missed = 0
        self.incomplete = 0
        self._ends: collections.deque[float] = collections.deque(
            maxlen=max(8, int(self.config.rate * 2)))
        self.last_duration = 0.0
        self.max_duration = 0.0
        # Per board: answering at the last cycle, and the rate limit of its silent/answers
        # again reports (a flapping board logged "answers again" 124 times in 13 min).
        self._answering = [True] * n
        self._next_report = [-math.inf] * n
        self._unreported = [0] * n
        # Its last silence was reported, so its return is too (reports come in pairs).
        self._silence_reported = [True] * n

    #: Shortest time between two silent/answers-again reports of one board [s].
    REPORT_INTERVAL = 10.0

    # ------------------------------------------------------------------------ control

    def start(self) -> None:
        """Start the thread (idempotent)."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='qbmove_bus', daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the thread and wait for it."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout)

    @property
    def running(self) -> bool:
        """Whether the thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def set_commands(self, commands: npt.ArrayLike) -> int:
        """
        Set the motor references, clamped by each board's codec; return how many it clamped.

        Parameters
        ----------
        commands : array_like, shape (n_boards, 2)
            Motor 1 and motor 2 references [rad]; NaN (or inf) leaves an entry unchanged.

        Returns
        -------
        int
            Entries clamped to ``motor_limits`` (the node counts them).

        """
        refs = np.asarray(commands, dtype=np.float64)
        if refs.shape != self._commands.shape:
            raise ValueError(f'commands must have shape {self._commands.shape}, '
                             f'got {refs.shape}')
        update = np.isfinite(refs)
        refs = np.where(update, refs, np.nan)
        clamped = 0
        for k, device_id in enumerate(self.bus.device_ids):
            if update[k].any():
                motor1, motor2, n = self.bus.boards[device_id].codec.clamp(*refs[k])
                refs[k] = motor1, motor2
                clamped += n
        with self._lock:
            self._commands[update] = refs[update]
        return clamped

    def commands(self) -> npt.NDArray[np.float64]:
        """Return a copy of the current motor references [rad] (NaN: none yet)."""
        with self._lock:
            return self._commands.copy()

    def latest(self) -> CycleResult | None:
        """Return the most recent cycle result."""
        with self._lock:
            return self._latest

    def motors_wanted(self) -> npt.NDArray[np.bool_]:
        """Return which boards are meant to have their motors on."""
        with self._lock:
            return self._want_on.copy()

    def set_motors(self, on: bool, indices: Sequence[int] | None = None
                   ) -> dict[int, MotorFailure]:
        """
        Switch the motors of some or all boards on or off, verified; return failures.

        Switching on holds every motor where it is: the references are set to the measured
        positions first.  Runs in the caller's thread under the bus lock (bounded by the
        bus's timeouts), so the cycle never interleaves stale references.

        Parameters
        ----------
        on : bool
            True powers the motors.
        indices : sequence of int, optional
            Board indices (bus order); default all.

        Returns
        -------
        dict
            Board index -> ``MotorFailure``, for the boards that did not reach the state.  A
            board that did not answer stays wanted on and is powered when it answers again.

        """
        bus = self.bus
        indices = range(len(bus.device_ids)) if indices is None else list(indices)
        failures: dict[int, MotorFailure] = {}
        with bus.lock:
            with self._lock:
                self._want_on[list(indices)] = bool(on)
            if not bus.ensure_open():
                text = f'port {bus.transport.port} is not available'
                return {k: MotorFailure(text, False) for k in indices}
            for k in indices:
                device_id = bus.device_ids[k]
                try:
                    if on:
                        refusal = self._power_on(k)
                        if refusal:
                            # Refused (encoder beyond the limit): not wanted on any more.
                            failures[k] = MotorFailure(refusal, True)
                            with self._lock:
                                self._want_on[k] = False
                    elif not bus.activate(device_id, False):
                        failures[k] = MotorFailure(
                            f'board {device_id} did not confirm deactivation', False)
                except (DeviceTimeoutError, ProtocolError, TransportError) as error:
                    failures[k] = MotorFailure(f'board {device_id}: {error}', False)
        return failures

    def _power_on(self, k: int) -> str | None:
        bus = self.bus
        device_id = bus.device_ids[k]
        board = bus.boards[device_id]
        if not board.verified:
            bus.read_board_config(device_id)
            if not board.verified:
                return board.identity_error
        positions = bus.get_measurements(device_id)
        if np.any(np.abs(positions) > ACTIVATION_LIMIT):
            # The firmware would refuse anyway (§2 notes); say why.
            return (f'board {device_id} cannot be activated: an encoder reads beyond '
                    f'{math.degrees(ACTIVATION_LIMIT):.1f} deg ({np.round(positions, 3)} rad);'
                    ' check the motor positions')
        hold = positions[:2]
        bus.set_inputs(device_id, float(hold[0]), float(hold[1]))
        with self._lock:
            self._commands[k] = board.codec.clamp(hold[0], hold[1])[:2]
        if not bus.activate(device_id, True):
            return (f'board {device_id} refused activation (check the motor positions: '
                    f'the firmware refuses beyond {math.degrees(ACTIVATION_LIMIT):.1f} deg)')
        return None

    # ------------------------------------------------------------------------ the loop

    def achieved_rate(self) -> float:
        """Return the cycle rate over the last ~2 s [Hz] (0 before two cycles)."""
        with self._lock:
            ends = list(self._ends)
        if len(ends) < 2 or ends[-1] <= ends[0]:
            return 0.0
        return (len(ends) - 1) / (ends[-1] - ends[0])

    def _board_event(self, k: int, level: str, text: str) -> None:
        # A board's return is reported when its silence was.
        if self._silence_reported[k]:
            self._event(level, text)

    def _report_silent(self, result: CycleResult) -> None:
        # Once when a board stops answering (the port is open: a lost port is its own report),
        # at most once per REPORT_INTERVAL; the next report counts the silences not reported.
        bus = self.bus
        now = bus.clock()
        for k, device_id in enumerate(bus.device_ids):
            answering = bus.boards[device_id].responding
            if not result.port_open:
                self._silence_reported[k] = True
            elif self._answering[k] and not answering:
                if now < self._next_report[k]:
                    self._unreported[k] += 1
                    self._silence_reported[k] = False
                else:
                    more = (f' ({self._unreported[k]} more times since the last report)'
                            if self._unreported[k] else '')
                    self._event('warn', f'board {device_id} stopped answering; probing it '
                                f'every {bus.config.reconnect_period:g} s{more}')
                    self._unreported[k] = 0
                    self._next_report[k] = now + self.REPORT_INTERVAL
                    self._silence_reported[k] = True
            self._answering[k] = answering

    def _event(self, level: str, text: str) -> None:
        if self.on_event is not None:
            try:
                self.on_event(level, text)
            except Exception:  # a logging callback must never kill the loop
                _log.exception('on_event failed')

    def _run(self) -> None:
        reduce_timer_slack()         # each cycle starts on a timed wait
        pin_current_thread(self.config.cpu_affinity)
        bus = self.bus
        clock = bus.clock
        period = self.config.period
        next_start = clock()
        was_open = None
        while not self._stop.is_set():
            now = clock()
            if now < next_start:
                if self._stop.wait(next_start - now):
                    break
            with self._lock:
                want_on = self._want_on.copy()
                refs = self._commands.copy()
            refs[~want_on] = np.nan
            try:
                result = bus.cycle(refs if want_on.any() else None)
                if result.port_open != was_open:
                    if result.port_open:
                        self._event('info', f'port {bus.transport.port} open')
                    elif was_open is not None:
                        self._event('warn', f'port {bus.transport.port} lost; reopening every '
                                    f'{bus.config.reconnect_period:g} s')
                    was_open = result.port_open
                if result.recovered or result.port_open:
                    self._recover(result)
                self._report_silent(result)
            except Exception as error:  # the loop must survive anything a board can cause
                _log.exception('bus cycle failed')
                self._event('error', f'bus cycle failed: {error!r}; reopening the port')
                # Whatever it was, a fresh port is the best next step (it reopens next cycle).
                bus.close()
                self._stop.wait(period)
                next_start = clock() + period
                continue
            end = clock()
            with self._lock:
                self._latest = result
                self._ends.append(end)
                self.cycles += 1
                if not result.ok.all():
                    self.incomplete += 1
                self.last_duration = result.duration
                self.max_duration = max(self.max_duration, result.duration)
                # Deadline of this slot is next_start + period.
                next_start += period
                if end > next_start:
                    overrun = int((end - next_start) // period) + 1
                    self.missed += overrun
                    next_start += overrun * period
            if self.on_cycle is not None:
                try:
                    self.on_cycle(result)
                except Exception:
                    _log.exception('on_cycle failed')

    def _recover(self, result: CycleResult) -> None:
        # A board answers again (after an unplug, or after it went silent): if its motors are
        # meant to be on, hold them at the measured positions and power them again.  A board
        # that answers but could not be verified yet is retried once per reconnect period.
        bus = self.bus
        now = bus.clock()
        retry = [k for k, device_id in enumerate(bus.device_ids)
                 if k not in result.recovered and result.ok[k]
                 and not bus.boards[device_id].verified
                 and bus.boards[device_id].identity_error is None
                 and now >= bus.boards[device_id].next_verify]
        if not result.recovered and not retry:
            return
        wanted = self.motors_wanted()
        with bus.lock:
            for k in (*result.recovered, *retry):
                self._recover_board(k, bool(wanted[k]))

    def _recover_board(self, k: int, wanted: bool) -> None:
        device_id = self.bus.device_ids[k]
        board = self.bus.boards[device_id]
        if not board.position_limits or not board.verified:
            # First contact with a board that was silent at configure (its resolutions are
            # needed before any tick is converted, §3.1), or after a reopen: whatever answers
            # at the port path must be the board configure read before it gets references.
            board.next_verify = self.bus.clock() + self.bus.config.reconnect_period
            try:
                self.bus.read_board_config(device_id)
            except (DeviceTimeoutError, ProtocolError, TransportError) as error:
                self._event('warn', f'board {device_id} answers but its configuration could '
                            f'not be read ({error}); retrying every '
                            f'{self.bus.config.reconnect_period:g} s, no motor references '
                            'until then')
                return
            if board.identity_error is not None:
                self._event('error', board.identity_error)
                return
        if board.watchdog is not None:
            # A board silent at configure never got it; a power-cycled one lost it.
            try:
                self.bus.set_watchdog(device_id)
            except TransportError as error:
                self._event('warn', f'board {device_id}: watchdog not set: {error}')
        if not wanted:
            self._board_event(k, 'info', f'board {device_id} answers again')
            return
        try:
            failure = self._power_on(k)
        except (DeviceTimeoutError, ProtocolError, TransportError) as error:
            failure = str(error)
        if failure:
            self._board_event(k, 'warn', f'board {device_id} answers again but: {failure}')
        else:
            self._board_event(k, 'info', f'board {device_id} answers again; motors '
                              're-activated at the measured positions')
