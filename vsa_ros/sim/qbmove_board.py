"""
A simulated qbmove board that talks the v6 protocol byte for byte like the NMMI firmware.

The board is transport-free: ``receive(data)`` feeds bytes through the firmware's receive state
machine and returns the bytes the board writes back (possibly none); ``step(dt)`` runs the 1 kHz
control cycles and the physics (``vsa_ros.sim.qbmove_physics``).  ``vsa_ros.sim.pty_bus`` puts
boards on pseudo-terminals; tests can use a board directly and stay deterministic.

What it reproduces (qbmove-protocol.md; FW-ADV 6.1.2 ``interruptions.c``/``command_processing.c``)

- Receive state machine §1.6: WAIT_START with a 3-byte window (``::`` starts a frame,
  ``? CR LF`` prints the info text unframed), WAIT_ID (own ID or broadcast 0, else UNLOAD),
  WAIT_LENGTH (LEN <= 1 or > 128 drops back), RECEIVE / UNLOAD of LEN bytes.  The listening ID
  is the active one (``c_mem``); replies carry the RAM one (``g_mem``), as in ``commWrite``.
- commProcess §2, §8: bad checksums and unknown commands are silently ignored; no reply to
  SET_INPUTS, ACTIVATE, SET_POS_STIFF, SET_WATCHDOG, SET_BAUDRATE and set-param; legacy ACKs
  ``:: ID 02 v v``; GET_ACCEL, GET_CYCLE_TIME and SET_INPUTS_ACK unanswered unless
  ``BoardConfig.firmware_62`` (then SET_INPUTS_ACK sets the inputs and answers
  ``:: ID 03 93 01 92``); GET replies built from the previous cycle's data (``g_measOld``,
  ``g_refOld``); new references take effect at the next cycle; GET_ACTIVATE reports ``g_ref``,
  whose on/off mask ACTIVATE sets at once (qbAPI asks 1 ms later, after a cycle).
- Parameter list §4.1 (1151 bytes on QBADV, 1201 on QBMMP, LEN byte ``total & 0xFF``, checksum
  over ``(total - 1) & 0xFF`` bytes, §1.5) and info text §4.3 in the firmware's formats; set-param
  writes RAM (``g_mem``) only; STORE_PARAMS makes it active (``c_mem``) and answers from the old
  ID after an ID change.
- FW-ADV sign quirk §3.5 (``sign_quirk``, default on: references stored negated, measurements
  sent negated, GET_INPUTS not negated, offsets negated for the motors); GET_CURR_AND_MEAS legacy
  layout §8.1 (``legacy_curr_and_meas``, default off); activation refused beyond +-26000 internal
  ticks; position-limit clamping in SET_INPUTS and SET_POS_STIFF (§3.2, §3.4); watchdog §3.7
  (a period of ``n`` counter ticks lasts ``n * 1024 / 25000`` s [I], so ``SET_WATCHDOG`` with
  ``v = cs / 2`` gives about ``cs`` centiseconds); CALIBRATE (deaf while it runs, §8.7).

Not reproduced: the limit of 6 packets per service call (bytes are processed at once), the
momentary PWM stop of STORE, the bootloader itself (the board goes deaf), v7 behaviour.
Baud rate: ``baudrate`` (2 Mbaud, or 460800 by ``BoardConfig.baudrate`` or SET_BAUDRATE); the
pty bus keeps a board silent to a client whose line speed differs, as a UART would be.

Public API: ``BoardConfig``, ``QbmoveBoard`` (``receive``, ``receive_replies``, ``step``,
``cycle``, ``power_cycle``, ``info_text``, ``param_list_body``, ``physics``,
``device_id``, ``motors_on``, ``time``, ``counters``), ``CYCLE_TIME``,
``WATCHDOG_TICK_SECONDS``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import random
import struct

import numpy as np

from vsa_ros.core import qbmove_protocol as qp
from vsa_ros.sim.qbmove_physics import (
    ENCODER_QUANTUM, encoder_ticks, QbmovePhysics, QbmovePhysicsParams, RAD_PER_INTERNAL_TICK)

__all__ = ['BoardConfig', 'CYCLE_TIME', 'QbmoveBoard', 'WATCHDOG_TICK_SECONDS']

#: Firmware control cycle [s] (§3.10).
CYCLE_TIME = 0.001
#: Duration of one watchdog counter tick [s] [I: from ``cmd_set_watchdog``'s 250/1024 factor].
WATCHDOG_TICK_SECONDS = 1024.0 / 25000.0
#: The "lost rotation" activation guard [internal ticks] (§2 notes).
ACTIVATION_GUARD = 26000
MAX_WATCHDOG_TIMER = 250
CALIB_CURRENT = 1000
#: UART clock dividers of the two line speeds [baud] (CMD_SET_BAUDRATE, §2).
_BAUD_DIVIDERS = {2_000_000: 3, 460_800: 13}
#: Current sensing of FW-ADV ``analog_read_end``: 12-bit ADC, zero at count 1638, then
#: ``(ADC - 1638) * 25771 >> 13`` mA, so the readings saturate at 7729 mA (§3.3).
ADC_MAX = 4095
ADC_ZERO = 1638
ADC_GAIN = 25771
ADC_SHIFT = 13
CALIBRATION_DIV = 100

_WAIT_START, _WAIT_ID, _WAIT_LENGTH, _RECEIVE, _UNLOAD = range(5)
_CONTROL_NAMES = {0: 'Position', 1: 'PWM', 2: 'Current', 3: 'Position and current',
                  4: 'Deflection', 5: 'Deflection and current'}
_CONTROL_LABELS = {0: ' Position', 1: ' PWM', 2: ' Current', 3: ' Position and current',
                   4: ' Deflection', 5: ' Deflection and current'}
_INPUT_MODE_MENU = b"0 -> Usb\n1 -> Shaft's position controls the motors\n"
_CONTROL_MODE_MENU = (b'0 -> Position\n1 -> PWM\n2 -> Current\n3 -> Position-Current\n'
                      b'4 -> Deflection\n5 -> Deflection-Current\n')
_YES_NO_MENU = b'0 -> Deactivate [NO]\n1 -> Activate [YES]\n'


def _int16(value: int) -> int:
    """Wrap to int16 as a C ``(int16)`` cast does."""
    return ((int(value) + 0x8000) & 0xFFFF) - 0x8000


def _int32(value: int) -> int:
    return ((int(value) + 0x80000000) & 0xFFFFFFFF) - 0x80000000


def _fixed(value: float) -> int:
    """Float gain to the firmware's int32 fixed point (``float * 65536``, truncated)."""
    return _int32(math.trunc(float(np.float32(value)) * 65536.0))


def _f32(value: float) -> float:
    return float(np.float32(value))


@dataclasses.dataclass
class BoardConfig:
    """
    Settings of one simulated board.

    Attributes
    ----------
    device_id : int
        Factory ID 1..255 (memInit sets 1).
    flavor : str
        ``'ADV'`` (qbmove Advanced, QBADV v6.1.2) or ``'MMP'`` (Maker Pro, QBMMP v6.1.0): picks
        the defaults below and the parameter-list length (1151 / 1201 bytes).
    sign_quirk : bool or None
        FW-ADV sign inversions (§3.5); None: on for ADV, off for MMP.  The default ADV matches
        what API7-legacy and the official ROS driver expect.
    legacy_curr_and_meas : bool
        Lay out GET_CURR_AND_MEAS as NMMI v6 really does (§8.1); default off (correct layout).
    firmware_62 : bool
        Behave as firmware >= 6.2.0: SET_INPUTS_ACK is handled and answered.
    firmware_version : str or None
        VERSION string of the info text; None: ``'QBADV v6.1.2'`` / ``'QBMMP v6.1.0'``.
    resolutions : tuple of 3 int
        Resolution shifts (param 7); memInit sets 1, 1, 1.
    watchdog_period : int or None
        Initial watchdog period in counter ticks (0 = off); None: 250 on ADV (about 10 s),
        0 on MMP (§3.6).
    motor_positions : tuple of 2 float
        Initial motor angles [rad] in the internal frame.
    voltage_mv : int
        Supply voltage printed by get-info [mV].
    pwm_limit : int
        ``PWM Limit`` printed by get-info.
    debug_value : int
        ``debug:`` value printed by get-info (a cycle timer on hardware).
    startup_activation : bool
        Param 4 in the factory memory: motors on at power-up (towards reference 0).
    watchdog_cuts_motors : bool
        When the watchdog fires, also switch the motor drivers off.  The 6.1.2 code only
        clears ``g_ref.onoff`` (GET_ACTIVATE then reads 0) and keeps driving the motors in the
        position modes; default False follows the code, True is the behaviour §3.7 describes.
    physics : QbmovePhysicsParams or None
        Physical parameters; None: defaults.
    baudrate : int
        Line speed of the board's UART at power-up [baud]: 2 000 000 (divider 3, the
        firmware's default) or 460 800 (divider 13), §3.8.
    seed : int
        Seed for current noise and the uninitialised bytes of the legacy layouts.

    """

    device_id: int = 1
    flavor: str = 'ADV'
    sign_quirk: bool | None = None
    legacy_curr_and_meas: bool = False
    firmware_62: bool = False
    firmware_version: str | None = None
    resolutions: tuple[int, int, int] = (1, 1, 1)
    watchdog_period: int | None = None
    motor_positions: tuple[float, float] = (0.0, 0.0)
    voltage_mv: int = 24000
    pwm_limit: int = 100
    debug_value: int = 0
    startup_activation: bool = False
    watchdog_cuts_motors: bool = False
    physics: QbmovePhysicsParams | None = None
    baudrate: int = 2_000_000
    seed: int = 0

    def __post_init__(self) -> None:
        if self.flavor not in ('ADV', 'MMP'):
            raise ValueError(f"flavor must be 'ADV' or 'MMP', got {self.flavor!r}")
        if not isinstance(self.device_id, int) or not 0 <= self.device_id <= 255:
            raise ValueError(f'device_id must be an int in 0..255, got {self.device_id}')
        if len(self.resolutions) != 3 or not all(0 <= r <= 15 for r in self.resolutions):
            raise ValueError(f'resolutions must be 3 shifts in 0..15, got {self.resolutions}')
        if self.sign_quirk is None:
            self.sign_quirk = self.flavor == 'ADV'
        if self.firmware_version is None:
            self.firmware_version = 'QBADV v6.1.2' if self.flavor == 'ADV' else 'QBMMP v6.1.0'
        if self.watchdog_period is None:
            self.watchdog_period = MAX_WATCHDOG_TIMER if self.flavor == 'ADV' else 0
        if not 0 <= self.watchdog_period <= 255:
            raise ValueError(f'watchdog_period must be in 0..255 ticks, '
                             f'got {self.watchdog_period}')
        if self.baudrate not in _BAUD_DIVIDERS:
            raise ValueError(f'baudrate must be 2000000 or 460800, got {self.baudrate}')


@dataclasses.dataclass
class _Memory:
    """The firmware's parameter memory (``g_mem`` / ``c_mem`` / EEPROM pages)."""

    id: int = 1   # noqa: A003 (firmware field name)
    k_p: int = 0
    k_i: int = 0
    k_d: int = 0
    k_p_c: int = 0
    k_i_c: int = 0
    k_d_c: int = 0
    k_p_dl: int = 0
    k_i_dl: int = 0
    k_d_dl: int = 0
    k_p_c_dl: int = 0
    k_i_c_dl: int = 0
    k_d_c_dl: int = 0
    activ: int = 0
    input_mode: int = 0
    control_mode: int = 0
    watchdog_period: int = 0
    pos_lim_flag: int = 1
    pos_lim_inf: list[int] = dataclasses.field(default_factory=lambda: [-30000, -30000])
    pos_lim_sup: list[int] = dataclasses.field(default_factory=lambda: [30000, 30000])
    res: list[int] = dataclasses.field(default_factory=lambda: [1, 1, 1])
    m_off: list[int] = dataclasses.field(default_factory=lambda: [0, 0, 0])
    m_mult: list[float] = dataclasses.field(default_factory=lambda: [1.0, 1.0, 1.0])
    max_stiffness: int = 6000
    current_limit: int = 1500
    max_step_neg: int = 0
    max_step_pos: int = 0
    baud_rate: int = 3


def _factory_memory(config: BoardConfig) -> _Memory:
    """Return the factory defaults of memInit (§3.6), flavour-dependent."""
    mem = _Memory(id=config.device_id)
    if config.sign_quirk:
        mem.k_p, mem.k_i, mem.k_d = _fixed(-0.1), 0, _fixed(-0.8)
        mem.k_p_c, mem.k_i_c, mem.k_d_c = _fixed(3), 0, 0
    else:
        mem.k_p, mem.k_i, mem.k_d = _fixed(0.1), 0, _fixed(0.8)
        mem.k_p_c, mem.k_i_c, mem.k_d_c = _fixed(5), 0, 0
    mem.k_p_dl, mem.k_i_dl, mem.k_d_dl = _fixed(-0.3), 0, _fixed(-0.02)
    mem.k_p_c_dl, mem.k_i_c_dl, mem.k_d_c_dl = _fixed(0.8), 0, _fixed(0.05)
    mem.watchdog_period = config.watchdog_period
    mem.baud_rate = _BAUD_DIVIDERS[config.baudrate]
    mem.activ = 0x03 if config.startup_activation else 0
    mem.res = list(config.resolutions)
    mem.max_stiffness = 3000 << mem.res[0]
    return mem


class QbmoveBoard:
    """
    One simulated qbmove: firmware (receive state machine, commProcess, 1 kHz cycle) + physics.

    Threads: ``receive`` may run in one thread while ``cycle``/``step`` run in another, as the
    firmware serves its UART between the phases of its control cycle (``receive_placed``); the
    pty bus's reader does so without a lock.  Two threads must not ``receive`` at once, nor
    ``step`` at once.

    Parameters
    ----------
    config : BoardConfig, optional
        Settings; defaults to an ADV board with ID 1.

    Examples
    --------
    >>> board = QbmoveBoard(BoardConfig(device_id=1))
    >>> board.receive(qp.encode_ping(1)).hex(' ')
    '3a 3a 01 02 00 00'
    >>> board.receive(qp.encode_set_inputs(1, 1000, -1000))
    b''

    """

    def __init__(self, config: BoardConfig | None = None) -> None:
        self.config = config if config is not None else BoardConfig()
        cfg = self.config
        self._sign = -1 if cfg.sign_quirk else 1
        self._garbage = random.Random(cfg.seed ^ 0x5A5A)
        self.physics = QbmovePhysics(cfg.physics, motor_positions=cfg.motor_positions,
                                     seed=cfg.seed)
        # Memory: RAM (g_mem), active copy (c_mem), EEPROM user page and default page.
        self._g_mem = _factory_memory(cfg)
        self._c_mem = copy.deepcopy(self._g_mem)
        self._eeprom = [copy.deepcopy(self._g_mem), copy.deepcopy(self._g_mem)]
        # Measurements and references, internal ticks / mA (g_meas, g_measOld, g_ref...).
        self._meas_pos = [0, 0, 0]
        self._meas_curr = [0, 0]
        self._meas_old_pos = [0, 0, 0]
        self._meas_old_curr = [0, 0]
        self._ref_pos = [0, 0]
        self._ref_onoff = 0
        self._ref_old_pos = [0, 0]
        self._ref_new_pos = [0, 0]
        self._ref_new_onoff = 0
        self._ref_pwm = [0, 0]
        self._ref_new_pwm = [0, 0]
        self._ref_old_pwm = [0, 0]
        self._ref_curr = [0, 0]
        self._ref_new_curr = [0, 0]
        self._ref_old_curr = [0, 0]
        # Receive state machine (interrupt_manager statics) and g_rx.
        self._state = _WAIT_START
        self._rx_queue = [0, 0, 0]
        self._rx_for_me = False
        self._packet_length = 0
        self._packet_index = 0
        self._packet_buffer = bytearray(128)
        self._rx_buffer = bytearray(128)
        self._rx_length = 0
        # One entry per reply the firmware writes: (index in the bytes being received of the
        # byte that completed its request, reply).
        self._out: list[tuple[int, bytes]] = []
        self._rx_pos = 0
        self._dispatch = self._build_dispatch()
        # SET_INPUTS clamps in position (+current) mode on FW-ADV, always on FW-MMP (§3.2).
        self._clamp_modes = (0, 3) if cfg.flavor == 'ADV' else (0, 1, 2, 3, 4, 5)
        # Timing, watchdog, calibration, misc.
        self.time = 0.0
        self._cycles = 0
        self._time_debt = 0.0
        self._last_rx_cycle = 0
        self._watchdog_enabled = self._g_mem.watchdog_period > 0
        self._watchdog_fired = False
        self._calibrating = False
        self._rx_disabled = False
        self._calib_counter = 0
        self._calib_phase = 'start'
        self._calib_pause = 0
        self._deaf = False
        #: The UART's line speed [baud]; set from the memory's divider at power-up.
        self.baudrate = 2_000_000
        self.counters = dict.fromkeys(
            ('activ', 'set_inputs', 'set_pos_stiff', 'get_meas', 'get_curr', 'get_curr_meas',
             'get_vel', 'get_activ', 'get_inputs', 'get_info', 'set_param', 'get_param', 'ping',
             'store_param', 'store_default', 'restore', 'init', 'bootloader', 'calibrate',
             'get_counts'), 0)
        self._power_up()

    def _power_up(self) -> None:
        # As FW-ADV main.c: references 0, g_refNew = g_ref, onoff = startup activation (written
        # to the drivers without the +-26000 guard), watchdog on iff its period != 0.
        self._read_encoders()
        self._meas_old_pos = list(self._meas_pos)
        self._ref_pos = [0, 0]
        self._ref_new_pos = [0, 0]
        self._ref_old_pos = [0, 0]
        self._ref_onoff = self._ref_new_onoff = self._c_mem.activ
        self.physics.motors_enabled = bool(self._c_mem.activ)
        self.baudrate = 460_800 if self._c_mem.baud_rate == 13 else 2_000_000
        self._watchdog_enabled = self._g_mem.watchdog_period > 0
        self._watchdog_fired = False
        self._last_rx_cycle = self._cycles
        self._state = _WAIT_START
        self._rx_queue = [0, 0, 0]

    def power_cycle(self) -> None:
        """
        Switch the board off and on: RAM reloads from the EEPROM user page (memRecall).

        The physics (motor and shaft angles) carries on; unsaved parameters are lost.
        """
        self._g_mem = copy.deepcopy(self._eeprom[0])
        self._c_mem = copy.deepcopy(self._g_mem)
        self._calibrating = self._deaf = self._rx_disabled = False
        self._out.clear()
        self._power_up()

    # ------------------------------------------------------------------ public accessors

    @property
    def device_id(self) -> int:
        """Return the ID the board listens to (the active ``c_mem`` copy)."""
        return self._c_mem.id

    @property
    def motors_on(self) -> bool:
        """Return whether the motor drivers are enabled (``MOTOR_ON_OFF``)."""
        return self.physics.motors_enabled

    @property
    def watchdog_period(self) -> int:
        """Return the watchdog period in counter ticks (0 = disabled)."""
        return self._g_mem.watchdog_period if self._watchdog_enabled else 0

    @property
    def resolutions(self) -> tuple[int, int, int]:
        """Return the resolution shifts."""
        return tuple(self._g_mem.res)  # type: ignore[return-value]

    @property
    def max_stiffness(self) -> int:
        """Return the active max_stiffness [internal ticks] (§3.4)."""
        return self._c_mem.max_stiffness

    @property
    def calibrating(self) -> bool:
        """Return True while CALIBRATE runs (RX is off from its first 10 Hz step to its end)."""
        return self._calibrating

    @property
    def watchdog_ticks(self) -> int:
        """Return the watchdog period in counter ticks (0: off; §3.7)."""
        return self._g_mem.watchdog_period

    def internal_positions(self) -> list[int]:
        """Return the current internal encoder readings (g_meas.pos) [internal ticks]."""
        return list(self._meas_pos)

    def internal_references(self) -> list[int]:
        """Return the active motor references (g_ref.pos) [internal ticks]."""
        return list(self._ref_pos)

    # --------------------------------------------------------------------- byte interface

    def receive(self, data: bytes | bytearray) -> bytes:
        """
        Feed received bytes through the firmware's RX state machine; return what it writes.

        Parameters
        ----------
        data : bytes-like
            Bytes from the host (any split).

        Returns
        -------
        bytes
            Reply bytes, in order (empty when nothing is answered).

        """
        return b''.join(self.receive_replies(data))

    def receive_replies(self, data: bytes | bytearray) -> list[bytes]:
        """
        Like ``receive``, but return each reply (frame, ACK or info text) separately.

        Parameters
        ----------
        data : bytes-like
            Bytes from the host (any split).

        """
        return [reply for _, reply in self.receive_placed(data)]

    def receive_placed(self, data: bytes | bytearray) -> list[tuple[int, bytes]]:
        """
        Like ``receive_replies``, with the place of each reply's cause in ``data``.

        Each entry is ``(index, reply)``: ``index`` is the position in ``data`` of the byte
        that completed the request (its checksum, or the LF of ``? CR LF``); the board starts
        sending right after it.  A bus uses it to see boards that answer at the same moment.

        May run while another thread runs ``cycle``: the firmware serves the UART between the
        phases of its control cycle too (``interrupt_manager`` between every step of
        ``function_scheduler``); replies read the previous cycle's snapshot, which a cycle
        replaces as a whole, and commands replace the values a cycle reads as a whole.

        Parameters
        ----------
        data : bytes-like
            Bytes from the host (any split).

        """
        if not data or self._deaf or self._rx_disabled:
            return []
        # Any received byte refreshes the watchdog (§3.7).  A stamp, not a counter reset, so a
        # cycle running at the same time cannot undo it.
        self._last_rx_cycle = self._cycles
        i, n = 0, len(data)
        while i < n:
            state = self._state
            if state == _RECEIVE:
                # Bulk copy of the packet body: same result as byte by byte, cheaper.
                take = min(self._packet_length - self._packet_index, n - i)
                index = self._packet_index
                self._packet_buffer[index:index + take] = data[i:i + take]
                self._packet_index = index + take
                i += take
                if self._packet_index >= self._packet_length:
                    self._rx_pos = i - 1
                    self._packet_complete()
                    if self._deaf or self._rx_disabled:
                        break
            elif state == _UNLOAD:
                take = min(self._packet_length, n - i)
                self._packet_length -= take
                i += take
                if self._packet_length == 0:
                    self._packet_index = 0
                    self._state = _WAIT_START
            else:
                self._rx_pos = i
                self._rx_byte(data[i])
                i += 1
        out = self._out
        self._out = []
        return out

    def _rx_byte(self, rx: int) -> None:
        state = self._state
        if state == _WAIT_START:
            queue = self._rx_queue
            queue[0], queue[1], queue[2] = queue[1], queue[2], rx
            if queue[1] == 0x3A and queue[2] == 0x3A:
                queue[0] = queue[1] = queue[2] = 0
                self._state = _WAIT_ID
            elif queue[0] == 0x3F and queue[1] == 0x0D and queue[2] == 0x0A:
                self._info_get(0)
        elif state == _WAIT_ID:
            self._rx_for_me = rx == self._c_mem.id or rx == 0
            self._packet_length = 0
            self._state = _WAIT_LENGTH
        elif state == _WAIT_LENGTH:
            if rx <= 1 or rx > 128:
                self._packet_length = 0
                self._state = _WAIT_START
            else:
                self._packet_length = rx
                self._packet_index = 0
                self._state = _RECEIVE if self._rx_for_me else _UNLOAD

    def _packet_complete(self) -> None:
        # End of RECEIVE: copy to g_rx (stale bytes beyond LEN stay), back to WAIT_START.
        length = self._packet_length
        self._rx_buffer[:length] = self._packet_buffer[:length]
        self._rx_length = length
        self._packet_index = self._packet_length = 0
        self._state = _WAIT_START
        self._comm_process()

    # ----------------------------------------------------------------------- commProcess

    def _write(self, body: bytes | bytearray, device_id: int | None = None) -> None:
        """CommWrite: ``:: g_mem.id (uint8)len body``."""
        dev = self._g_mem.id if device_id is None else device_id
        self._out.append((self._rx_pos,
                          bytes((0x3A, 0x3A, dev & 0xFF, len(body) & 0xFF)) + bytes(body)))

    def _ack(self, value: int, device_id: int | None = None) -> None:
        self._write(bytes((value, value)), device_id)

    def _reply(self, command: int, payload: bytes) -> None:
        body = bytes((command,)) + payload
        self._write(body + bytes((qp.checksum(body),)))

    def _build_dispatch(self) -> dict[int, object]:
        C = qp.Command
        table = {
            C.GET_MEASUREMENTS: self._cmd_get_measurements,
            C.GET_INPUTS: self._cmd_get_inputs,
            C.GET_CURRENTS: self._cmd_get_currents,
            C.GET_CURR_AND_MEAS: self._cmd_get_curr_and_meas,
            C.SET_INPUTS: self._cmd_set_inputs,
            C.SET_POS_STIFF: self._cmd_set_pos_stiff,
            C.GET_VELOCITIES: self._cmd_get_velocities,
            C.ACTIVATE: self._cmd_activate,
            C.SET_WATCHDOG: self._cmd_set_watchdog,
            C.GET_ACTIVATE: self._cmd_get_activate,
            C.SET_BAUDRATE: self._cmd_set_baudrate,
            C.GET_INFO: self._cmd_get_info,
            C.SET_ZEROS: self._cmd_set_zeros,
            C.GET_PARAM_LIST: self._cmd_get_param_list,
            C.PING: self._cmd_ping,
            C.STORE_PARAMS: self._cmd_store_params,
            C.STORE_DEFAULT_PARAMS: self._cmd_store_default_params,
            C.RESTORE_PARAMS: self._cmd_restore_params,
            C.INIT_MEM: self._cmd_init_mem,
            C.BOOTLOADER: self._cmd_bootloader,
            C.CALIBRATE: self._cmd_calibrate,
        }
        if self.config.flavor == 'ADV':
            table[C.GET_COUNTERS] = self._cmd_get_counters      # QBADV only
        if self.config.firmware_62:
            table[C.SET_INPUTS_ACK] = self._cmd_set_inputs_ack
        return {int(k): v for k, v in table.items()}

    def _comm_process(self) -> None:
        buf = self._rx_buffer
        length = self._rx_length
        chk = 0
        for byte in buf[:length - 1]:
            chk ^= byte
        if chk != buf[length - 1]:
            return      # wrong checksum: silently ignored (§1.6)
        handler = self._dispatch.get(buf[0])
        if handler is not None:     # unknown commands are silently ignored
            handler()

    def _wire_pos(self, internal: int, index: int) -> int:
        res = self._g_mem.res[index]
        if self._sign < 0:
            return _int16(-(internal >> res))
        return _int16(internal >> res)

    def _cmd_get_measurements(self) -> None:
        pos = self._meas_old_pos
        self._reply(qp.Command.GET_MEASUREMENTS,
                    struct.pack('>3h', *(self._wire_pos(pos[i], i) for i in range(3))))
        self.counters['get_meas'] += 1

    def _cmd_get_currents(self) -> None:
        curr = self._meas_old_curr
        self._reply(qp.Command.GET_CURRENTS, struct.pack('>2h', _int16(curr[0]), _int16(curr[1])))
        self.counters['get_curr'] += 1

    def _cmd_get_curr_and_meas(self) -> None:
        pos = [self._wire_pos(self._meas_old_pos[i], i) for i in range(3)]
        curr = [_int16(c) for c in self._meas_old_curr]
        if self.config.legacy_curr_and_meas:
            # §8.1: position i lands at body offset (i << 2) + 5 of a 12-byte buffer: p1 at
            # 5..6, p2 at 9..10, p3 past the end (lost); 7..8 are stale stack bytes.
            body = bytearray(12)
            body[0] = qp.Command.GET_CURR_AND_MEAS
            body[1:5] = struct.pack('>2h', *curr)
            body[7:9] = self._garbage.randbytes(2)
            body[5:7] = struct.pack('>h', pos[0])
            body[9:11] = struct.pack('>h', pos[1])
            body[11] = qp.checksum(body[:11])
            self._write(body)
        else:
            self._reply(qp.Command.GET_CURR_AND_MEAS, struct.pack('>5h', *curr, *pos))
        self.counters['get_curr_meas'] += 1

    def _cmd_get_velocities(self) -> None:
        # §8.2: velocities never computed (zero) and written at (i << 2) + 1 into 8 bytes.
        body = bytearray(8)
        body[0] = qp.Command.GET_VELOCITIES
        body[3:5] = self._garbage.randbytes(2)
        body[7] = qp.checksum(body[:7])
        self._write(body)
        self.counters['get_vel'] += 1

    def _cmd_get_inputs(self) -> None:
        # Not negated even on ADV (§3.5), from the previous cycle's references.
        ref = self._ref_old_pos
        res = self._g_mem.res
        self._reply(qp.Command.GET_INPUTS, struct.pack(
            '>2h', _int16(ref[0] >> res[0]), _int16(ref[1] >> res[1])))
        self.counters['get_inputs'] += 1

    def _cmd_get_activate(self) -> None:
        self._reply(qp.Command.GET_ACTIVATE, bytes((self._ref_onoff & 0xFF,)))
        self.counters['get_activ'] += 1

    def _cmd_ping(self) -> None:
        self._write(bytes((qp.Command.PING, qp.Command.PING)))
        self.counters['ping'] += 1

    def _cmd_get_counters(self) -> None:
        self._reply(qp.Command.GET_COUNTERS, struct.pack(
            '>20H', *(v & 0xFFFF for v in self.counters.values())))
        self.counters['get_counts'] += 1

    def _cmd_activate(self) -> None:
        self._activate(self._rx_buffer[1])
        self.counters['activ'] += 1

    def _activate(self, mask: int) -> None:
        self._ref_new_onoff = mask
        if self._g_mem.control_mode in (0, 3, 4, 5):
            self._ref_new_pos = [self._meas_pos[0], self._meas_pos[1]]
        # Safety start position: the "lost rotation" guard.
        if any(abs(p) > ACTIVATION_GUARD for p in self._meas_pos):
            self._ref_new_onoff = 0
        self.physics.motors_enabled = bool(self._ref_new_onoff)
        # The firmware loads g_ref.onoff at its next 1 ms cycle, which always runs before a
        # GET_ACTIVATE that follows on the wire (qbAPI sends it 1 ms later); bytes handed over
        # together would otherwise see the old mask (§12).
        self._ref_onoff = self._ref_new_onoff

    def _set_inputs(self) -> None:
        buf = self._rx_buffer
        a, b = struct.unpack_from('>2h', buf, 1)
        mem, cmem = self._g_mem, self._c_mem
        # New lists assigned whole: a cycle running meanwhile sees the old or the new pair.
        refs = list(self._ref_new_pos)
        if mem.control_mode == 2:
            self._ref_new_curr = [a, b]
        elif mem.control_mode == 1:
            self._ref_new_pwm = [a, b]
        else:
            if self._sign < 0:
                refs = [_int32((-a) << mem.res[0]), _int32((-b) << mem.res[1])]
            else:
                refs = [_int32(a << mem.res[0]), _int32(b << mem.res[1])]
        if cmem.pos_lim_flag and mem.control_mode in self._clamp_modes:
            refs = [min(max(refs[i], cmem.pos_lim_inf[i]), cmem.pos_lim_sup[i])
                    for i in range(2)]
        self._ref_new_pos = refs
        self.counters['set_inputs'] += 1

    def _cmd_set_inputs(self) -> None:
        self._set_inputs()

    def _cmd_set_inputs_ack(self) -> None:
        # Firmware >= 6.2 only; the reply format is inferred (§2: one ACK byte).
        self._set_inputs()
        self._reply(qp.Command.SET_INPUTS_ACK, bytes((qp.ACK_OK,)))

    def _cmd_set_pos_stiff(self) -> None:
        pos, stiff = struct.unpack_from('>2h', self._rx_buffer, 1)
        mem, cmem = self._g_mem, self._c_mem
        pos = pos << mem.res[0]
        if pos > cmem.pos_lim_sup[0] - cmem.max_stiffness:
            pos = cmem.pos_lim_sup[0] - cmem.max_stiffness
        if pos < cmem.pos_lim_inf[0] + cmem.max_stiffness:
            pos = cmem.pos_lim_inf[0] + cmem.max_stiffness
        # (int32)(((float) max_stiffness / 32768.0) * stiff), single precision on the 8051.
        scale = np.float32(np.float32(cmem.max_stiffness) / np.float32(32768.0))
        stiff = _int32(math.trunc(float(np.float32(scale * np.float32(stiff)))))
        if self._sign < 0:
            self._ref_new_pos = [-(pos + stiff), -(pos - stiff)]
        else:
            self._ref_new_pos = [pos + stiff, pos - stiff]
        self.counters['set_pos_stiff'] += 1

    def _cmd_set_watchdog(self) -> None:
        value = self._rx_buffer[1]
        if value <= 0:
            self._watchdog_enabled = False
            self._g_mem.watchdog_period = 0
        else:
            value = min(value, MAX_WATCHDOG_TIMER)
            self._g_mem.watchdog_period = ((value * 2 * 250) >> 10) & 0xFF
            self._watchdog_enabled = True
            self._watchdog_fired = False

    def _cmd_set_baudrate(self) -> None:
        self._c_mem.baud_rate = self._rx_buffer[1]
        self.baudrate = 460_800 if self._rx_buffer[1] == 13 else 2_000_000

    def _cmd_get_info(self) -> None:
        info_type = struct.unpack_from('>H', self._rx_buffer, 1)[0]
        self._info_get(info_type)
        self.counters['get_info'] += 1

    def _info_get(self, info_type: int) -> None:
        if info_type == 0:
            self._out.append((self._rx_pos, self.info_text().encode('ascii')))

    def _cmd_set_zeros(self) -> None:
        mem = self._g_mem
        for i in range(3):
            value = struct.unpack_from('>h', self._rx_buffer, 1 + 2 * i)[0]
            if self._sign < 0 and i != 2:
                value = -value
            mem.m_off[i] = _int32(value << mem.res[i])
        self._ack(qp.ACK_OK)
        self.counters['set_param'] += 1

    def _cmd_get_param_list(self) -> None:
        index = struct.unpack_from('>H', self._rx_buffer, 1)[0]
        if index == 0:
            self._write(self.param_list_body())
        else:
            self._set_param(index)
        self.counters['get_param'] += 1

    def _set_param(self, index: int) -> None:
        buf = self._rx_buffer
        mem, cmem = self._g_mem, self._c_mem
        double_loop = cmem.control_mode in (3, 5)
        if index == 1:
            mem.id = buf[3]
        elif index in (2, 3):
            gains = [_fixed(v) for v in struct.unpack_from('>3f', buf, 3)]
            names = {(2, False): ('k_p', 'k_i', 'k_d'), (2, True): ('k_p_dl', 'k_i_dl', 'k_d_dl'),
                     (3, False): ('k_p_c', 'k_i_c', 'k_d_c'),
                     (3, True): ('k_p_c_dl', 'k_i_c_dl', 'k_d_c_dl')}[(index, double_loop)]
            for name, gain in zip(names, gains):
                setattr(mem, name, gain)
        elif index == 4:
            mem.activ = buf[3]
        elif index == 5:
            mem.input_mode = buf[3]
        elif index == 6:
            mem.control_mode = buf[3]
        elif index == 7:
            mem.res = [buf[3], buf[4], buf[5]]
        elif index == 8:
            offsets = struct.unpack_from('>3h', buf, 3)
            # Not negated here even on ADV (only SET_ZEROS negates; the list reads back negated).
            mem.m_off = [_int32(offsets[i] << mem.res[i]) for i in range(3)]
        elif index == 9:
            mem.m_mult = [_f32(v) for v in struct.unpack_from('>3f', buf, 3)]
        elif index == 10:
            mem.pos_lim_flag = buf[3]
        elif index == 11:
            limits = struct.unpack_from('>4i', buf, 3)
            mem.pos_lim_inf = [_int32(limits[0] << mem.res[0]), _int32(limits[2] << mem.res[1])]
            mem.pos_lim_sup = [_int32(limits[1] << mem.res[0]), _int32(limits[3] << mem.res[1])]
        elif index == 12:
            neg, pos = struct.unpack_from('>2i', buf, 3)
            if neg <= 0:
                mem.max_step_neg = neg
            if pos >= 0:
                mem.max_step_pos = pos
        elif index == 13:
            mem.current_limit = struct.unpack_from('>h', buf, 3)[0]
        self.counters['set_param'] += 1

    def _mem_store(self, page: int) -> None:
        self._c_mem = copy.deepcopy(self._g_mem)
        self._eeprom[page] = copy.deepcopy(self._g_mem)

    def _cmd_store_params(self) -> None:
        mem, cmem = self._g_mem, self._c_mem
        if cmem.input_mode == 0:
            ref = list(self._ref_new_pos)
            for i in range(2):
                if cmem.m_mult[i] != mem.m_mult[i]:
                    ref[i] = _int32(math.trunc(ref[i] / cmem.m_mult[i]))
                    ref[i] = _int32(math.trunc(ref[i] * mem.m_mult[i]))
                if cmem.m_off[i] != mem.m_off[i]:
                    ref[i] += mem.m_off[i] - cmem.m_off[i]
            if cmem.pos_lim_flag:
                for i in range(2):
                    ref[i] = min(max(ref[i], cmem.pos_lim_inf[i]), cmem.pos_lim_sup[i])
            self._ref_new_pos = ref
        old_id = cmem.id
        self._mem_store(0)
        self._ack(qp.ACK_OK, device_id=old_id if old_id != mem.id else None)
        self.counters['store_param'] += 1

    def _cmd_store_default_params(self) -> None:
        self._mem_store(1)
        self._ack(qp.ACK_OK)
        self.counters['store_default'] += 1

    def _cmd_restore_params(self) -> None:
        self._g_mem = copy.deepcopy(self._eeprom[1])
        self._mem_store(0)
        self._ack(qp.ACK_OK)
        self.counters['restore'] += 1

    def _cmd_init_mem(self) -> None:
        self._g_mem = _factory_memory(self.config)
        self._g_mem.id = 1
        self._mem_store(0)
        self._mem_store(1)
        self._ack(qp.ACK_OK)
        self.counters['init'] += 1

    def _cmd_bootloader(self) -> None:
        self._ack(qp.ACK_OK)
        self.counters['bootloader'] += 1
        self._deaf = True   # jumps to the bootloader; no more v6 protocol

    def _cmd_calibrate(self) -> None:
        self._calibrating = True
        self._calib_counter = 0
        self._calib_phase = 'start'
        self._calib_pause = 0
        self._ack(qp.ACK_OK)
        self.counters['calibrate'] += 1

    # ----------------------------------------------------------------- formatted outputs

    def info_text(self) -> str:
        """
        Return the INFO_ALL text exactly as ``infoPrepare`` prints it (§4.3).

        Uses the present state (the firmware prints live values, ``g_meas``/``g_refOld``).
        """
        mem, cmem = self._g_mem, self._c_mem
        sign = self._sign
        lines = ['\r\nFirmware version: ', self.config.firmware_version, '.\r\n\r\n',
                 'DEVICE INFO\r\n', f'ID: {cmem.id}\r\n', 'Number of sensors: 3\r\n',
                 f'PWM Limit: {self.config.pwm_limit}\r\n', '\r\n',
                 'MOTOR INFO\r\n', 'Motor references']
        mode = mem.control_mode
        lines.append({0: ' - Position: ', 3: ' - Position: ', 2: ' - Currents: ',
                      1: ' - Pwm: ', 4: ' - Deflection ', 5: ' - Deflection '}.get(mode, ''))
        for i in range(2):
            if mode == 2:
                value = self._ref_old_curr[i]
            elif mode == 1:
                value = self._ref_old_pwm[i]
            elif mode in (4, 5):
                value = (self._ref_old_pos[i] + self._meas_pos[2]) >> cmem.res[i]
            else:
                value = sign * (self._ref_old_pos[i] >> cmem.res[i])
            lines.append(f'{_int16(value)} ')
        lines.append('\r\n')
        lines.append('Motor enabled: ' + ('YES\r\n' if self._ref_onoff & 0x03 else 'NO\r\n'))
        lines.append('\r\nMEASUREMENTS INFO\r\n')
        lines.append('Sensor value:\r\n')
        for i in range(3):
            lines.append(f'{i + 1} -> {_int16(sign * (self._meas_pos[i] >> cmem.res[i]))}\r\n')
        lines.append(f'Voltage (mV): {self.config.voltage_mv}\r\n')
        lines.append(f'Current 1 (mA): {self._meas_curr[0]}\r\n')
        lines.append(f'Current 2 (mA): {self._meas_curr[1]}\r\n')
        lines.append('\r\nDEVICE PARAMETERS\r\n')
        double_loop = cmem.control_mode in (3, 5)
        pos_gains = ((cmem.k_p_dl, cmem.k_i_dl, cmem.k_d_dl) if double_loop
                     else (cmem.k_p, cmem.k_i, cmem.k_d))
        curr_gains = ((cmem.k_p_c_dl, cmem.k_i_c_dl, cmem.k_d_c_dl) if double_loop
                      else (cmem.k_p_c, cmem.k_i_c, cmem.k_d_c))
        for title, gains in (('PID Controller:', pos_gains),
                             ('Current PID Controller:', curr_gains)):
            lines.append(title + '\r\n')
            for name, gain in zip('PID', gains):
                lines.append('%s -> %f\r\n' % (name, _f32(gain / 65536.0)))
        lines.append('\r\n')
        lines.append('Startup activation: YES\r\n' if cmem.activ == 0x03
                     else 'Startup activation: NO\r\n')
        if cmem.input_mode == 0:
            lines.append('Input mode: USB\r\n')
        elif cmem.input_mode == 1:
            lines.append('Input mode: Sensor 3\r\n')
        lines.append('Control Mode: ' + _CONTROL_NAMES.get(cmem.control_mode, '')
                     + ('\r\n' if cmem.control_mode in _CONTROL_NAMES else ''))
        lines.append('Sensor resolution:\r\n')
        for i in range(3):
            lines.append(f'{i + 1} -> {cmem.res[i]}\r\n')
        lines.append('Measurement Offset:\r\n')
        for i in range(3):
            if sign < 0 and i == 2:
                value = (-cmem.m_off[i]) >> cmem.res[i]
            else:
                value = cmem.m_off[i] >> cmem.res[i]
            lines.append(f'{i + 1} -> {value}\r\n')
        lines.append('Measurement Multiplier:\r\n')
        for i in range(3):
            lines.append('%d -> %f\r\n' % (i + 1, cmem.m_mult[i]))
        lines.append(f'Position limit active: {mem.pos_lim_flag}\r\n')
        for i in range(2):
            lines.append(f'Position limit motor {i + 1}: inf -> '
                         f'{mem.pos_lim_inf[i] >> mem.res[i]}  ')
            lines.append(f'sup -> {mem.pos_lim_sup[i] >> mem.res[i]}\r\n')
        lines.append(f'Max stiffness: {mem.max_stiffness >> mem.res[0]}\r\n')
        lines.append(f'Current limit: {mem.current_limit}\r\n')
        lines.append(f'debug: {self.config.debug_value}\r\n')
        return ''.join(lines)

    def param_list_body(self) -> bytes:
        """
        Return the GET_PARAM_LIST (index 0) body as ``get_param_list`` builds it (§4.1, §1.5).

        1151 bytes on ADV, 1201 on MMP: CMD, NUM_OF_PARAMS = 13, 50-byte slots, menus at 652,
        802 and 952, and a checksum over only ``(length - 1) & 0xFF`` bytes (the firmware's
        ``LCRChecksum`` takes a uint8 length).
        """
        cmem = self._c_mem
        length = 1151 if self.config.flavor == 'ADV' else 1201
        data = bytearray(length)
        data[0] = qp.Command.GET_PARAM_LIST
        data[1] = 13

        def put(offset: int, blob: bytes) -> None:
            data[offset:offset + len(blob)] = blob

        T = qp.ParamType
        double_loop = cmem.control_mode in (3, 5)
        data[2], data[3], data[4] = T.UINT8, 1, cmem.id & 0xFF
        put(5, b'1 - Device ID:')
        gains = ((cmem.k_p_dl, cmem.k_i_dl, cmem.k_d_dl) if double_loop
                 else (cmem.k_p, cmem.k_i, cmem.k_d))
        data[52], data[53] = T.FLOAT, 3
        put(54, struct.pack('>3f', *(_f32(_f32(g) / 65536.0) for g in gains)))
        put(66, b'2 - Position PID [P, I, D]:')
        gains = ((cmem.k_p_c_dl, cmem.k_i_c_dl, cmem.k_d_c_dl) if double_loop
                 else (cmem.k_p_c, cmem.k_i_c, cmem.k_d_c))
        data[102], data[103] = T.FLOAT, 3
        put(104, struct.pack('>3f', *(_f32(_f32(g) / 65536.0) for g in gains)))
        put(116, b'3 - Current PID [P, I, D]:')

        def flag(base: int, value: int, label: bytes, menu: int) -> None:
            # Label, its NUL, then the byte naming the menu (§4.1).
            data[base], data[base + 1], data[base + 2] = T.FLAG, 1, value & 0xFF
            put(base + 3, label + b'\x00')
            data[base + 3 + len(label) + 1] = menu

        flag(152, cmem.activ, b'4 - Startup Activation:' + (b' YES' if cmem.activ else b' NO'),
             3)
        if cmem.input_mode == 0:
            flag(202, cmem.input_mode, b'5 - Input mode: Usb', 1)
        elif cmem.input_mode == 1:
            flag(202, cmem.input_mode, b'5 - Input mode: Encoder 3', 1)
        else:
            data[202], data[203], data[204] = T.FLAG, 1, cmem.input_mode & 0xFF
        label = _CONTROL_LABELS.get(cmem.control_mode)
        if label is not None:
            flag(252, cmem.control_mode, b'6 - Control mode:' + label.encode(), 2)
        else:
            data[252], data[253], data[254] = T.FLAG, 1, cmem.control_mode & 0xFF
        data[302], data[303] = T.UINT8, 3
        put(304, bytes(r & 0xFF for r in cmem.res))
        put(307, b'7 - Resolutions:')
        data[352], data[353] = T.INT16, 3
        offsets = []
        for i in range(3):
            value = cmem.m_off[i] >> cmem.res[i]
            offsets.append(_int16(-value if (self._sign < 0 and i != 2) else value))
        put(354, struct.pack('>3h', *offsets))
        put(360, b'8 - Measurement Offsets:')
        data[402], data[403] = T.FLOAT, 3
        put(404, struct.pack('>3f', *cmem.m_mult))
        put(416, b'9 - Multipliers:')
        flag(452, cmem.pos_lim_flag,
             b'10 - Pos. limit active:' + (b' YES' if cmem.pos_lim_flag else b' NO'), 3)
        data[502], data[503] = T.INT32, 4
        limits = []
        for i in range(2):
            limits += [_int32(cmem.pos_lim_inf[i] >> cmem.res[i]),
                       _int32(cmem.pos_lim_sup[i] >> cmem.res[i])]
        put(504, struct.pack('>4i', *limits))
        put(520, b'11 - Pos. limits [inf, sup]:')
        data[552], data[553] = T.INT32, 2
        put(554, struct.pack('>2i', cmem.max_step_neg, cmem.max_step_pos))
        put(562, b'12 - Max steps [neg, pos]:')
        data[602], data[603] = T.INT16, 1
        put(604, struct.pack('>h', _int16(cmem.current_limit)))
        put(606, b'13 - Current limit:')
        put(652, _INPUT_MODE_MENU)
        put(802, _CONTROL_MODE_MENU)
        # The firmware copies strlen(input_mode_menu) = 51 bytes of the 42-byte yes/no menu;
        # what lies past its NUL is unknown stack content [I], here zeros.
        put(952, _YES_NO_MENU)
        data[length - 1] = qp.checksum(data[:(length - 1) & 0xFF])
        return bytes(data)

    # ------------------------------------------------------------------- control cycle

    def step(self, dt: float = CYCLE_TIME) -> int:
        """
        Advance board time by ``dt``, running one firmware cycle + physics per whole 1 ms.

        Fractions of a millisecond are carried over to the next call.

        Parameters
        ----------
        dt : float
            Time [s], >= 0.

        Returns
        -------
        int
            Number of 1 ms cycles run.

        """
        if not (math.isfinite(dt) and dt >= 0):
            raise ValueError(f'dt must be finite and >= 0, got {dt}')
        self._time_debt += dt
        n = int(self._time_debt / CYCLE_TIME + 1e-9)
        self._time_debt -= n * CYCLE_TIME
        for _ in range(n):
            self.cycle()
        return n

    def cycle(self) -> None:
        """Run one 1 ms firmware loop: encoders, motor control, state update, then the physics."""
        self._read_encoders()
        self._motor_control()
        self._read_currents()
        if self._calibrating:
            self._calib_counter += 1
            if self._calib_counter >= CALIBRATION_DIV:
                self._calib_counter = 0
                self._calibration_step()
        # Load k-1 state, then k+1 (function_scheduler).
        self._meas_old_pos = list(self._meas_pos)
        self._meas_old_curr = list(self._meas_curr)
        self._ref_old_pos = list(self._ref_pos)
        self._ref_old_pwm = list(self._ref_pwm)
        self._ref_old_curr = list(self._ref_curr)
        self._ref_pos = list(self._ref_new_pos)
        self._ref_onoff = self._ref_new_onoff
        self._ref_pwm = list(self._ref_new_pwm)
        self._ref_curr = list(self._ref_new_curr)
        # Watchdog (§3.7): no RX for the period sets g_refNew.onoff = 0 (main.c).  The motor
        # drivers (MOTOR_ON_OFF) are only switched by ACTIVATE, and position modes do not look
        # at onoff, so on FW-ADV 6.1.2 the motors keep being driven; GET_ACTIVATE reads 0.
        cycles_since_rx = self._cycles + 1 - self._last_rx_cycle
        if (self._watchdog_enabled and self._g_mem.watchdog_period > 0
                and not self._watchdog_fired
                and cycles_since_rx * CYCLE_TIME
                >= self._g_mem.watchdog_period * WATCHDOG_TICK_SECONDS):
            self._watchdog_fired = True
            self._ref_new_onoff = 0
            if self.config.watchdog_cuts_motors or self._c_mem.control_mode == 2:
                self.physics.motors_enabled = False
        if cycles_since_rx == 1:
            self._watchdog_fired = False
        self.physics.step(CYCLE_TIME)
        self._cycles += 1
        self.time = self._cycles * CYCLE_TIME

    def _read_encoders(self) -> None:
        # encoder_reading adds g_mem.m_off (RAM: SET_ZEROS acts at once) and multiplies by
        # c_mem.m_mult (active copy).
        mem = self._g_mem
        mults = self._c_mem.m_mult
        angles = self.physics.angles()
        for i in range(3):
            if i == 2 and self._sign < 0:
                # FW-ADV reads the shaft encoder negated, offset inside the negation
                # (encoder_reading: value = -(raw + m_off)); its raw frame is mirrored.
                raw = -(encoder_ticks(-angles[i]) + mem.m_off[i])
            else:
                raw = encoder_ticks(angles[i]) + mem.m_off[i]
            mult = mults[i]
            self._meas_pos[i] = raw if mult == 1.0 else _int32(math.trunc(raw * mult))

    def _read_currents(self) -> None:
        # Current sign follows the PWM direction; on ADV (negative gains) that is the opposite
        # of the internal-frame torque, so wire currents share the sign of wire positions [I].
        # The magnitude goes through the firmware's ADC conversion (quantised, saturating at
        # 7729 mA instead of wrapping at 16 bits); the sign is the PWM direction's (§3.3).
        for i, current in enumerate(self.physics.currents()):
            adc = min(ADC_MAX, ADC_ZERO + round(abs(current) * 1000.0 * (1 << ADC_SHIFT)
                                                / ADC_GAIN))
            magnitude = ((adc - ADC_ZERO) * ADC_GAIN) >> ADC_SHIFT
            self._meas_curr[i] = -magnitude if current * self._sign < 0 else magnitude

    def _motor_control(self) -> None:
        mem = self._c_mem
        physics = self.physics
        if mem.input_mode == 1:
            for i in range(2):
                ref = self._meas_old_pos[2]
                if mem.pos_lim_flag:
                    ref = min(max(ref, mem.pos_lim_inf[i]), mem.pos_lim_sup[i])
                self._ref_pos[i] = ref
        mode = mem.control_mode
        if mode in (0, 3):
            targets = self._ref_pos
        elif mode in (4, 5):
            shaft = self._meas_pos[2]
            targets = [(-(r - shaft)) if self._sign < 0 else (r + shaft) for r in self._ref_pos]
        elif mode == 1:
            # PWM mode: duty -100..100 as a speed command (positive duty turns against the
            # internal frame on ADV, whose gains are negative).
            q = physics.motor_positions
            tau = physics.params.motor_time_constant
            vmax = physics.params.motor_max_speed
            targets = [
                (q[i] + self._sign * self._ref_pwm[i] / 100.0 * vmax * tau)
                / RAD_PER_INTERNAL_TICK for i in range(2)]
        else:
            # Current mode: modelled as holding still.
            q1, q2, _ = physics.angles()
            targets = [q1 / RAD_PER_INTERNAL_TICK, q2 / RAD_PER_INTERNAL_TICK]
        # The servo drives the *measured* position (encoder + offset, times multiplier) to the
        # reference: invert that map, aiming at the middle of the encoder's 16-tick quantum so
        # the settled reading equals the reference (as the firmware's PID would make it).
        angles = []
        for i in range(2):
            mult = mem.m_mult[i] if mem.m_mult[i] != 0 else 1.0
            ticks = targets[i] / mult - self._g_mem.m_off[i] + ENCODER_QUANTUM / 2
            angles.append(ticks * RAD_PER_INTERNAL_TICK)
        physics.set_motor_references(angles[0], angles[1])

    def _calibration_step(self) -> None:
        # interruptions.c calibration(), called at 10 Hz (§3.4).  RX is ignored throughout.
        phase = self._calib_phase
        step = 65536 // 720          # 0.5 degree in internal ticks
        if phase == 'start':
            self._rx_disabled = True        # ISR_RS485_RX_Disable()
            self._ref_new_pos = [0, 0]
            if not self._ref_new_onoff & 0x03:
                self.physics.motors_enabled = True
            self._calib_phase, self._calib_pause = 'pause1', 0
        elif phase == 'pause1':
            self._calib_pause += 1
            if self._calib_pause == 10:
                self._calib_phase = 'continue1'
        elif phase == 'continue1':
            self._ref_new_pos = [self._ref_new_pos[0] + step, self._ref_new_pos[1] - step]
            reached = any(c > CALIB_CURRENT for c in self._meas_curr)
            # Simulator guard, not in the firmware: stop at the position limits in case the
            # current never reaches the threshold (e.g. with a physics of tiny c_t).
            runaway = abs(self._ref_new_pos[0]) > self._c_mem.pos_lim_sup[0]
            if reached or runaway:
                self._g_mem.max_stiffness = self._ref_pos[0]
                self._ref_new_pos = [0, 0]
                self._calib_phase, self._calib_pause = 'pause2', 0
        elif phase == 'pause2':
            self._calib_pause += 1
            if self._calib_pause == 10:
                self._calib_phase = 'continue2'
        else:
            if not self._ref_new_onoff & 0x03:
                self.physics.motors_enabled = False
            self._mem_store(1)
            self._mem_store(0)
            self._calibrating = False
            self._rx_disabled = False       # ISR_RS485_RX_Enable()
