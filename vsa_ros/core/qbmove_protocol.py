r"""
Codec for the qbrobotics qbmove v6 ("legacy") serial protocol.

Pure module (standard library and numpy only, no serial port): it turns requests into bytes and
bytes into replies.  It is the one place where encoder ticks and milliamperes become SI units
(qbmove-protocol.md §3.1, §3.3); everything above it speaks rad and A.

Public API (stable; the driver in ``vsa_ros.io`` and the simulator in ``vsa_ros.sim`` use it):

Framing (§1)
    ``checksum(data) -> int``, ``encode_frame(device_id, command, payload=b'') -> bytes``,
    ``Frame`` (device_id, command, payload; ``to_bytes()``), ``FrameParser`` (streaming,
    resynchronising, with drop counters in ``FrameParser.stats``), ``parse_frame(data)``.
Constants
    ``Command`` (IntEnum of command codes, §2), ``ParamType``, ``Param`` (§4.2), ``ACK_OK``,
    ``ACK_ERROR``, ``BROADCAST_ID``, ``INFO_REQUEST_UNFRAMED`` (``b'?\r\n'``), ``BAUD_DIVIDER``,
    ``PARAM_SPECS`` (index -> (ParamType, count)), ``MAX_REQUEST_LEN`` (128, §1.6).
Encoders (one per request, all return ``bytes``)
    ``encode_ping``, ``encode_activate``, ``encode_get_activate``, ``encode_set_inputs``,
    ``encode_set_inputs_ack``, ``encode_set_pos_stiff``, ``encode_get_measurements``,
    ``encode_get_currents``, ``encode_get_curr_and_meas``, ``encode_get_inputs``,
    ``encode_get_info``, ``encode_get_param_list``, ``encode_set_param``, ``encode_store_params``,
    ``encode_store_default_params``, ``encode_restore_params``, ``encode_init_mem``,
    ``encode_calibrate``, ``encode_bootloader``, ``encode_set_watchdog``, ``encode_set_zeros``,
    ``encode_set_baudrate``, ``encode_get_velocities``, ``encode_get_counters``,
    ``encode_command`` (any command without payload).
Decoders (take a ``Frame``; raise ``ProtocolError`` on a frame of the wrong kind)
    ``decode_ping``, ``decode_ack``, ``decode_get_activate``, ``decode_measurements``,
    ``decode_currents``, ``decode_curr_and_meas``, ``decode_curr_and_meas_legacy``,
    ``decode_inputs``, ``decode_set_inputs_ack``; on raw bytes: ``decode_param_list`` (§4.1,
    long-packet quirks §1.5) and ``parse_info`` (§4.3, incl. ``Max stiffness: N``).
Units (§3.1, §3.3)
    ``rad_per_tick(resolution)``, ``ticks_to_rad``, ``rad_to_ticks``, ``ma_to_amp``,
    ``amp_to_ma``; ``BoardCodec`` (one board's resolutions and motor limits: clamps a motor
    reference and converts its ticks, readings, limits and max stiffness).
Errors
    ``ProtocolError`` (base, a ``ValueError``), ``ChecksumError``, ``DeviceTimeoutError``.

Byte order is big-endian throughout (§1.3).  Request frames are ``':' ':' ID LEN CMD payload
CHK`` with ``LEN = len(payload) + 2`` and ``CHK = XOR(CMD, payload)`` (§1.1); replies use the
same frame with the replying board's own ID (§1.2).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import re
import struct
from typing import NamedTuple, Sequence

import numpy as np
import numpy.typing as npt

__all__ = [
    'ACK_ERROR', 'ACK_OK', 'BAUD_DIVIDER', 'BoardCodec', 'BROADCAST_ID', 'ChecksumError',
    'Command', 'CurrentsAndMeasurements', 'DeviceInfo', 'DeviceTimeoutError', 'Frame',
    'FrameParser', 'HEADER', 'INFO_REQUEST_UNFRAMED', 'MAX_REQUEST_LEN', 'Measurements',
    'MotorPair', 'Param', 'PARAM_SPECS', 'ParamEntry', 'ParamList', 'ParamType', 'ParserStats',
    'ProtocolError', 'amp_to_ma', 'checksum', 'decode_ack', 'decode_curr_and_meas',
    'decode_curr_and_meas_legacy', 'decode_currents', 'decode_get_activate', 'decode_inputs',
    'decode_measurements', 'decode_param_list', 'decode_ping', 'decode_set_inputs_ack',
    'encode_activate', 'encode_bootloader', 'encode_calibrate', 'encode_command', 'encode_frame',
    'encode_get_activate', 'encode_get_counters', 'encode_get_curr_and_meas',
    'encode_get_currents', 'encode_get_info', 'encode_get_inputs', 'encode_get_measurements',
    'encode_get_param_list', 'encode_get_velocities', 'encode_init_mem', 'encode_ping',
    'encode_restore_params', 'encode_set_baudrate', 'encode_set_inputs', 'encode_set_inputs_ack',
    'encode_set_param', 'encode_set_pos_stiff', 'encode_set_watchdog', 'encode_set_zeros',
    'encode_store_default_params', 'encode_store_params', 'ma_to_amp', 'pack_param_values',
    'parse_frame', 'parse_info', 'rad_per_tick', 'rad_to_ticks', 'ticks_to_rad',
    'unpack_param_values',
]


# ------------------------------------------------------------------------------------ errors

class ProtocolError(ValueError):
    """
    A reply that does not follow the protocol (wrong command, length or content).

    Subclasses ``ValueError`` so callers that treat malformed input generically still work.
    """


class ChecksumError(ProtocolError):
    """A frame whose XOR checksum (§1.1) does not match."""


class DeviceTimeoutError(ProtocolError, TimeoutError):
    """No complete reply arrived in time (raised by transports; shared by all layers)."""


# ------------------------------------------------------------------------------ constants

HEADER = b'::'
BROADCAST_ID = 0
ACK_OK = 1
ACK_ERROR = 0
#: Longest LEN byte a v6 board accepts in a request (§1.6 WAIT_LENGTH).
MAX_REQUEST_LEN = 128
#: The unframed info request of qbAPI ``RS485GetInfo`` (§1.6, §12).
INFO_REQUEST_UNFRAMED = b'?\r\n'
#: CMD_SET_BAUDRATE divider byte per baud rate (§2, §3.8).
BAUD_DIVIDER = {2_000_000: 3, 460_800: 13}


class Command(enum.IntEnum):
    """Command codes of the v6 protocol (§2; qbAPI ``commands.h``)."""

    PING = 0
    SET_ZEROS = 1
    STORE_PARAMS = 3
    STORE_DEFAULT_PARAMS = 4
    RESTORE_PARAMS = 5
    GET_INFO = 6
    SET_VALUE = 7
    GET_VALUE = 8
    BOOTLOADER = 9
    INIT_MEM = 10
    CALIBRATE = 11
    GET_PARAM_LIST = 12
    HAND_CALIBRATE = 13
    ACTIVATE = 128
    GET_ACTIVATE = 129
    SET_INPUTS = 130
    GET_INPUTS = 131
    GET_MEASUREMENTS = 132
    GET_CURRENTS = 133
    GET_CURR_AND_MEAS = 134
    SET_POS_STIFF = 135
    GET_EMG = 136
    GET_VELOCITIES = 137
    GET_COUNTERS = 138
    GET_ACCEL = 139
    GET_CURR_DIFF = 140
    SET_CURR_DIFF = 141
    SET_CUFF_INPUTS = 142
    SET_WATCHDOG = 143
    SET_BAUDRATE = 144
    EXT_DRIVE = 145
    GET_JOYSTICK = 146
    SET_INPUTS_ACK = 147
    SET_SYNERGIES = 148
    GET_SYNERGIES = 149
    GET_CYCLE_TIME = 150


class ParamType(enum.IntEnum):
    """Data type codes of the parameter list slots (§4.1)."""

    FLAG = 0
    INT8 = 1
    UINT8 = 2
    INT16 = 3
    UINT16 = 4
    INT32 = 5
    UINT32 = 6
    FLOAT = 7
    DOUBLE = 8
    STRING = 9


class Param(enum.IntEnum):
    """Parameter indices of a v6 qbmove (§4.2; 14 and 15 are v7 only)."""

    ID = 1
    POS_PID = 2
    CURR_PID = 3
    STARTUP_ACTIVATION = 4
    INPUT_MODE = 5
    CONTROL_MODE = 6
    RESOLUTION = 7
    MEAS_OFFSET = 8
    MEAS_MULTIPLIER = 9
    POS_LIMIT_FLAG = 10
    POS_LIMITS = 11
    MAX_STEPS = 12
    CURRENT_LIMIT = 13
    RATE_LIMITER = 14
    SERIAL_NUMBER = 15


#: struct format character per data type; FLAG values travel as one unsigned byte.
_TYPE_FORMAT = {
    ParamType.FLAG: 'B', ParamType.INT8: 'b', ParamType.UINT8: 'B', ParamType.INT16: 'h',
    ParamType.UINT16: 'H', ParamType.INT32: 'i', ParamType.UINT32: 'I', ParamType.FLOAT: 'f',
    ParamType.DOUBLE: 'd',
}

#: What a set-param request carries per index (§4.2): (type, number of values).
PARAM_SPECS: dict[int, tuple[ParamType, int]] = {
    Param.ID: (ParamType.UINT8, 1),
    Param.POS_PID: (ParamType.FLOAT, 3),
    Param.CURR_PID: (ParamType.FLOAT, 3),
    Param.STARTUP_ACTIVATION: (ParamType.UINT8, 1),
    Param.INPUT_MODE: (ParamType.UINT8, 1),
    Param.CONTROL_MODE: (ParamType.UINT8, 1),
    Param.RESOLUTION: (ParamType.UINT8, 3),
    Param.MEAS_OFFSET: (ParamType.INT16, 3),
    Param.MEAS_MULTIPLIER: (ParamType.FLOAT, 3),
    Param.POS_LIMIT_FLAG: (ParamType.UINT8, 1),
    Param.POS_LIMITS: (ParamType.INT32, 4),
    Param.MAX_STEPS: (ParamType.INT32, 2),
    Param.CURRENT_LIMIT: (ParamType.INT16, 1),
    Param.RATE_LIMITER: (ParamType.UINT8, 1),
    Param.SERIAL_NUMBER: (ParamType.UINT32, 1),
}

_INT_RANGES = {
    'b': (-128, 127), 'B': (0, 255), 'h': (-32768, 32767), 'H': (0, 65535),
    'i': (-2 ** 31, 2 ** 31 - 1), 'I': (0, 2 ** 32 - 1),
}


# ------------------------------------------------------------------------------- framing

def checksum(data: bytes | bytearray | memoryview) -> int:
    """
    Return the 8-bit XOR ("LCR") of ``data`` (§1.1).

    Parameters
    ----------
    data : bytes-like
        The bytes to cover: CMD and payload (header and LEN excluded).

    """
    # int.from_bytes + fold would be faster for long data, but frames are <= 255 bytes and
    # the per-frame cost is dominated by the call itself.
    chk = 0
    for byte in data:
        chk ^= byte
    return chk


def _check_id(device_id: int) -> None:
    if not isinstance(device_id, int) or isinstance(device_id, bool):
        raise TypeError(f'device_id must be an int, got {type(device_id).__name__}')
    if not 0 <= device_id <= 255:
        raise ValueError(f'device_id must be in 0..255, got {device_id}')


def encode_frame(device_id: int, command: int, payload: bytes = b'') -> bytes:
    """
    Build one frame ``:: ID LEN CMD payload CHK`` (§1.1).

    Parameters
    ----------
    device_id : int
        Target ID 0..255 (0 = broadcast) or, for a reply, the board's own ID.
    command : int
        Command byte 0..255 (a ``Command`` or, for legacy ACKs, ``ACK_OK``/``ACK_ERROR``).
    payload : bytes
        At most 253 bytes, so that LEN fits one byte.

    """
    _check_id(device_id)
    if not 0 <= int(command) <= 255:
        raise ValueError(f'command must be in 0..255, got {command}')
    if len(payload) > 253:
        raise ValueError(f'payload must be at most 253 bytes, got {len(payload)}')
    command = int(command)
    return (bytes((0x3A, 0x3A, device_id, len(payload) + 2, command)) + bytes(payload)
            + bytes((command ^ checksum(payload),)))


class Frame(NamedTuple):
    """
    One validated frame (request or reply); a named tuple, cheap to build on the hot path.

    Attributes
    ----------
    device_id : int
        Byte 2 of the frame.
    command : int
        Byte 4 (the command, or the ACK value of a legacy ACK, §1.4).
    payload : bytes
        The bytes between the command and the checksum.

    """

    device_id: int
    command: int
    payload: bytes

    def to_bytes(self) -> bytes:
        """Return the frame as it goes on the wire."""
        return encode_frame(self.device_id, self.command, self.payload)


def parse_frame(data: bytes | bytearray) -> Frame:
    """
    Parse exactly one complete frame.

    Raises ``ProtocolError`` for a bad header or length, ``ChecksumError`` for a bad XOR.

    Parameters
    ----------
    data : bytes-like
        ``LEN + 4`` bytes starting with ``::``.

    """
    if len(data) < 6 or data[0] != 0x3A or data[1] != 0x3A:
        raise ProtocolError(f'not a frame: {bytes(data[:8]).hex(" ")}')
    length = data[3]
    if length < 2 or len(data) != length + 4:
        raise ProtocolError(f'frame length byte {length} does not match {len(data)} bytes')
    body = bytes(data[4:4 + length - 1])
    if checksum(body) != data[-1]:
        raise ChecksumError(f'checksum {data[-1]:#04x} != {checksum(body):#04x}')
    return Frame(data[2], body[0], body[1:])


@dataclasses.dataclass(slots=True)
class ParserStats:
    """
    Counters of a ``FrameParser``, one per reason a byte or frame is dropped.

    Attributes
    ----------
    frames : int
        Frames yielded (checksum good).
    garbage_bytes : int
        Bytes skipped while looking for a ``::`` header (includes the rest of a rejected
        candidate frame, which is rescanned byte by byte).
    bad_checksum : int
        Candidate frames rejected for a wrong XOR.
    bad_length : int
        Candidate frames rejected for LEN < 2 or LEN > ``max_len``.
    truncated : int
        Incomplete candidate frames abandoned: by ``FrameParser.reset()`` (e.g. after a
        timeout), or because a complete valid frame followed inside their claimed length.
    bytes_in : int
        All bytes fed.

    """

    frames: int = 0
    garbage_bytes: int = 0
    bad_checksum: int = 0
    bad_length: int = 0
    truncated: int = 0
    bytes_in: int = 0

    def dropped(self) -> int:
        """Return the number of rejected candidate frames (checksum, length, truncation)."""
        return self.bad_checksum + self.bad_length + self.truncated


class FrameParser:
    """
    Streaming frame parser that resynchronises after garbage, split packets and bad checksums.

    Feed it bytes as they arrive; it yields every complete frame whose checksum is good, in
    order.  A rejected candidate (bad LEN or XOR) drops only its first ``:`` and the scan
    resumes one byte later, so a good frame that starts inside a corrupted one is still found.
    It never yields a frame whose checksum fails.

    Parameters
    ----------
    max_len : int
        Largest LEN accepted (255 for replies; 128 to mimic a board's receiver, §1.6).

    Examples
    --------
    >>> parser = FrameParser()
    >>> parser.feed(bytes.fromhex('00 3a 3a 01 02 00 00'))
    [Frame(device_id=1, command=0, payload=b'')]

    """

    def __init__(self, max_len: int = 255) -> None:
        if not 2 <= max_len <= 255:
            raise ValueError(f'max_len must be in 2..255, got {max_len}')
        self.max_len = max_len
        self.stats = ParserStats()
        self._buffer = bytearray()

    @property
    def pending(self) -> int:
        """Bytes held while waiting for the rest of a frame."""
        return len(self._buffer)

    def reset(self) -> None:
        """Discard buffered bytes (an incomplete frame counts as ``truncated``)."""
        if self._buffer:
            if self._buffer.startswith(HEADER):
                self.stats.truncated += 1
            else:
                self.stats.garbage_bytes += len(self._buffer)
            self._buffer.clear()

    @staticmethod
    def _complete_tail_frame(buf: bytearray, begin: int, n: int) -> int | None:
        start = buf.find(HEADER, begin)
        while 0 <= start <= n - 6:
            length = buf[start + 3]
            if length >= 2 and start + 4 + length == n:
                chk = 0
                for byte in buf[start + 4:n - 1]:
                    chk ^= byte
                if chk == buf[n - 1]:
                    return start
            start = buf.find(HEADER, start + 1)
        return None

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """
        Add bytes and return the frames they complete (possibly none).

        Parameters
        ----------
        data : bytes-like
            Any number of bytes, any split.

        """
        n = len(data)
        self.stats.bytes_in += n
        buf = self._buffer
        if (not buf and n >= 6 and data[0] == 0x3A and data[1] == 0x3A
                and data[3] + 4 == n and 2 <= data[3] <= self.max_len):
            # Fast path, the usual case of a driver reading one whole reply: the general scan
            # below would give exactly this frame.
            chk = 0
            for byte in data[4:n - 1]:
                chk ^= byte
            if chk == data[n - 1]:
                self.stats.frames += 1
                return [Frame(data[2], data[4], bytes(data[5:n - 1]))]
        buf += data
        frames: list[Frame] = []
        stats = self.stats
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(HEADER, pos)
            if start < 0:
                # Keep a trailing ':' that may be the first half of a header.
                keep = n - 1 if n > pos and buf[n - 1] == 0x3A else n
                stats.garbage_bytes += keep - pos
                pos = keep
                break
            stats.garbage_bytes += start - pos
            pos = start
            if n - start < 4:
                break
            length = buf[start + 3]
            if length < 2 or length > self.max_len:
                stats.bad_length += 1
                stats.garbage_bytes += 1
                pos = start + 1
                continue
            end = start + 4 + length
            if end > n:
                # Incomplete candidate.  If a later header starts a complete, valid frame
                # that ends exactly at the end of the data, the candidate was garbage (e.g. a
                # corrupted byte that looked like '::' with a large LEN): take the later frame
                # now instead of stalling until the candidate's LEN bytes arrive.
                later = self._complete_tail_frame(buf, start + 1, n)
                if later is None:
                    break
                stats.truncated += 1
                stats.garbage_bytes += later - start
                pos = later
                continue
            chk = 0
            for byte in buf[start + 4:end - 1]:
                chk ^= byte
            if chk != buf[end - 1]:
                stats.bad_checksum += 1
                stats.garbage_bytes += 1
                pos = start + 1
                continue
            frames.append(Frame(buf[start + 2], buf[start + 4], bytes(buf[start + 5:end - 1])))
            stats.frames += 1
            pos = end
        del buf[:pos]
        return frames


# ------------------------------------------------------------------------------ encoders

@functools.lru_cache(maxsize=4096)
def encode_command(device_id: int, command: int) -> bytes:
    """
    Return the (cached) frame of a command without payload: ``:: ID 02 CMD CMD``.

    Parameters
    ----------
    device_id : int
        Target ID 0..255.
    command : int
        Command byte.

    """
    return encode_frame(device_id, command)


_S_2H = struct.Struct('>BBBBBhhB')   # header, id, len, cmd, 2 x int16, chk


def _int16(name: str, value: int) -> int:
    if not -32768 <= value <= 32767:
        raise ValueError(f'{name} must fit int16 (-32768..32767), got {value}')
    return value


def _xor16(value: int) -> int:
    return ((value >> 8) ^ value) & 0xFF


def _encode_2h(device_id: int, command: int, a: int, b: int, names: tuple[str, str]) -> bytes:
    # Hot path (SET_INPUTS at >= 500 Hz on 4 boards): one struct.pack, XOR folded on ints.
    try:
        return _S_2H.pack(0x3A, 0x3A, device_id, 6, command, a, b,
                          command ^ _xor16(a) ^ _xor16(b))
    except struct.error:
        _check_id(device_id)
        _int16(names[0], int(a))
        _int16(names[1], int(b))
        raise


def encode_ping(device_id: int) -> bytes:
    """Return CMD_PING, ``:: ID 02 00 00``."""
    return encode_command(device_id, Command.PING)


def encode_activate(device_id: int, on: bool) -> bytes:
    """
    Return CMD_ACTIVATE with mask 0x03 (both motors on) or 0x00 (off); v6 sends no reply.

    Parameters
    ----------
    device_id : int
        Target ID.
    on : bool
        True switches both motors on.

    """
    return _encode_activate(device_id, bool(on))


@functools.lru_cache(maxsize=1024)
def _encode_activate(device_id: int, on: bool) -> bytes:
    return encode_frame(device_id, Command.ACTIVATE, b'\x03' if on else b'\x00')


def encode_get_activate(device_id: int) -> bytes:
    """Return CMD_GET_ACTIVATE."""
    return encode_command(device_id, Command.GET_ACTIVATE)


def encode_set_inputs(device_id: int, motor1: int, motor2: int) -> bytes:
    """
    Return CMD_SET_INPUTS (no reply on v6).

    Parameters
    ----------
    device_id : int
        Target ID.
    motor1, motor2 : int
        Motor references in wire ticks (int16; use ``rad_to_ticks``).

    """
    return _encode_2h(device_id, Command.SET_INPUTS, motor1, motor2, ('motor1', 'motor2'))


def encode_set_inputs_ack(device_id: int, motor1: int, motor2: int) -> bytes:
    """
    Return CMD_SET_INPUTS_ACK (answered only by firmware >= 6.2.0 and v7, §2).

    Parameters
    ----------
    device_id : int
        Target ID.
    motor1, motor2 : int
        Motor references in wire ticks (int16).

    """
    return _encode_2h(device_id, Command.SET_INPUTS_ACK, motor1, motor2, ('motor1', 'motor2'))


def encode_set_pos_stiff(device_id: int, position: int, stiffness: int) -> bytes:
    """
    Return CMD_SET_POS_STIFF (no reply; semantics in §3.4).

    Parameters
    ----------
    device_id : int
        Target ID.
    position : int
        Equilibrium position in wire ticks (int16).
    stiffness : int
        Fraction of the calibrated co-contraction, -32768..32767 (32768 = max_stiffness).

    """
    return _encode_2h(device_id, Command.SET_POS_STIFF, position, stiffness,
                      ('position', 'stiffness'))


def encode_get_measurements(device_id: int) -> bytes:
    """Return CMD_GET_MEASUREMENTS."""
    return encode_command(device_id, Command.GET_MEASUREMENTS)


def encode_get_currents(device_id: int) -> bytes:
    """Return CMD_GET_CURRENTS."""
    return encode_command(device_id, Command.GET_CURRENTS)


def encode_get_curr_and_meas(device_id: int) -> bytes:
    """Return CMD_GET_CURR_AND_MEAS (buggy on NMMI v6 firmware, §8.1)."""
    return encode_command(device_id, Command.GET_CURR_AND_MEAS)


def encode_get_inputs(device_id: int) -> bytes:
    """Return CMD_GET_INPUTS."""
    return encode_command(device_id, Command.GET_INPUTS)


def encode_get_velocities(device_id: int) -> bytes:
    """Return CMD_GET_VELOCITIES (never computed on v6, §8.2)."""
    return encode_command(device_id, Command.GET_VELOCITIES)


def encode_get_counters(device_id: int) -> bytes:
    """Return CMD_GET_COUNTERS (QBADV debug counters)."""
    return encode_command(device_id, Command.GET_COUNTERS)


@functools.lru_cache(maxsize=1024)
def encode_get_info(device_id: int, info_type: int = 0) -> bytes:
    """
    Return CMD_GET_INFO; a v6 board answers with unframed ASCII (§1.5, §4.3).

    Parameters
    ----------
    device_id : int
        Target ID.
    info_type : int
        uint16; 0 = INFO_ALL, the only type a qbmove answers.

    """
    if not 0 <= info_type <= 0xFFFF:
        raise ValueError(f'info_type must be a uint16, got {info_type}')
    return encode_frame(device_id, Command.GET_INFO, struct.pack('>H', info_type))


def encode_get_param_list(device_id: int) -> bytes:
    """Return CMD_GET_PARAM_LIST with index 0 (read the whole list, §4.1)."""
    return encode_frame(device_id, Command.GET_PARAM_LIST, b'\x00\x00')


def pack_param_values(index: int, values: Sequence[float | int] | float | int) -> bytes:
    """
    Pack the typed values of parameter ``index`` big-endian, checked against ``PARAM_SPECS``.

    Parameters
    ----------
    index : int
        Parameter index 1..15 (§4.2).
    values : sequence of numbers, or one number
        Exactly the count the parameter has; integers in range of its type.

    """
    if index not in PARAM_SPECS:
        raise ValueError(f'index must be one of {sorted(PARAM_SPECS)}, got {index}')
    ptype, count = PARAM_SPECS[index]
    if isinstance(values, (int, float, np.integer, np.floating)):
        values = [values]
    values = list(values)
    if len(values) != count:
        raise ValueError(f'values for parameter {index} must have {count} entries, '
                         f'got {len(values)}')
    fmt = _TYPE_FORMAT[ptype]
    if fmt in _INT_RANGES:
        low, high = _INT_RANGES[fmt]
        checked = []
        for value in values:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(f'values for parameter {index} must be integers, got {value}')
            value = int(value)
            if not low <= value <= high:
                raise ValueError(f'values for parameter {index} must be in {low}..{high}, '
                                 f'got {value}')
            checked.append(value)
        values = checked
    else:
        values = [float(v) for v in values]
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f'values for parameter {index} must be finite, got {values}')
    return struct.pack(f'>{count}{fmt}', *values)


def unpack_param_values(index: int, data: bytes) -> tuple[float | int, ...]:
    """
    Unpack the values of parameter ``index`` from the bytes after the index in a set request.

    Parameters
    ----------
    index : int
        Parameter index (§4.2).
    data : bytes
        At least ``count * size`` bytes.

    """
    ptype, count = PARAM_SPECS[index]
    fmt = f'>{count}{_TYPE_FORMAT[ptype]}'
    size = struct.calcsize(fmt)
    if len(data) < size:
        raise ProtocolError(f'parameter {index} needs {size} bytes, got {len(data)}')
    return struct.unpack(fmt, data[:size])


def encode_set_param(device_id: int, index: int,
                     values: Sequence[float | int] | float | int) -> bytes:
    """
    Return CMD_GET_PARAM_LIST with index >= 1, which sets one parameter (no reply on v6, §4.2).

    The value lives in RAM until CMD_STORE_PARAMS.

    Parameters
    ----------
    device_id : int
        Target ID.
    index : int
        Parameter index (``Param``).
    values : sequence of numbers, or one number
        Typed per ``PARAM_SPECS`` (e.g. POS_PID: three floats; POS_LIMITS: four int32 wire
        ticks [inf1, sup1, inf2, sup2]).

    """
    return encode_frame(device_id, Command.GET_PARAM_LIST,
                        struct.pack('>H', index) + pack_param_values(index, values))


def encode_store_params(device_id: int) -> bytes:
    """Return CMD_STORE_PARAMS (legacy ACK, from the old ID after an ID change)."""
    return encode_command(device_id, Command.STORE_PARAMS)


def encode_store_default_params(device_id: int) -> bytes:
    """Return CMD_STORE_DEFAULT_PARAMS (legacy ACK)."""
    return encode_command(device_id, Command.STORE_DEFAULT_PARAMS)


def encode_restore_params(device_id: int) -> bytes:
    """Return CMD_RESTORE_PARAMS (legacy ACK)."""
    return encode_command(device_id, Command.RESTORE_PARAMS)


def encode_init_mem(device_id: int) -> bytes:
    """Return CMD_INIT_MEM (legacy ACK; factory defaults)."""
    return encode_command(device_id, Command.INIT_MEM)


def encode_calibrate(device_id: int) -> bytes:
    """Return CMD_CALIBRATE (legacy ACK, then the board is deaf while calibrating, §8.7)."""
    return encode_command(device_id, Command.CALIBRATE)


def encode_bootloader(device_id: int) -> bytes:
    """Return CMD_BOOTLOADER (legacy ACK)."""
    return encode_command(device_id, Command.BOOTLOADER)


def encode_set_watchdog(device_id: int, centiseconds: int) -> bytes:
    """
    Return CMD_SET_WATCHDOG; the byte is ``centiseconds // 2`` as qbAPI sends it (§2, §3.7).

    Parameters
    ----------
    device_id : int
        Target ID.
    centiseconds : int
        Watchdog period 0..500 cs; 0 disables it.

    """
    if not 0 <= centiseconds <= 500:
        raise ValueError(f'centiseconds must be in 0..500, got {centiseconds}')
    return encode_frame(device_id, Command.SET_WATCHDOG, bytes((int(centiseconds) // 2,)))


def encode_set_zeros(device_id: int, offsets: Sequence[int]) -> bytes:
    """
    Return v6 CMD_SET_ZEROS with three int16 offsets (wire ticks; ADV sign quirk §3.5).

    Parameters
    ----------
    device_id : int
        Target ID.
    offsets : sequence of 3 int
        Motor 1, motor 2, shaft offsets.

    """
    offsets = list(offsets)
    if len(offsets) != 3:
        raise ValueError(f'offsets must have 3 entries, got {len(offsets)}')
    for i, value in enumerate(offsets):
        _int16(f'offsets[{i}]', int(value))
    return encode_frame(device_id, Command.SET_ZEROS, struct.pack('>3h', *offsets))


def encode_set_baudrate(device_id: int, baudrate: int) -> bytes:
    """
    Return CMD_SET_BAUDRATE for 2 000 000 or 460 800 baud (no reply; the rate changes at once).

    Parameters
    ----------
    device_id : int
        Target ID.
    baudrate : int
        One of ``BAUD_DIVIDER``.

    """
    if baudrate not in BAUD_DIVIDER:
        raise ValueError(f'baudrate must be one of {sorted(BAUD_DIVIDER)}, got {baudrate}')
    return encode_frame(device_id, Command.SET_BAUDRATE, bytes((BAUD_DIVIDER[baudrate],)))


# ------------------------------------------------------------------------------ decoders

class Measurements(NamedTuple):
    """Positions of one board in wire ticks (int16): motor 1, motor 2, output shaft."""

    motor1: int
    motor2: int
    shaft: int


class MotorPair(NamedTuple):
    """Two per-motor values in wire units (currents in mA, or references in ticks)."""

    motor1: int
    motor2: int


class CurrentsAndMeasurements(NamedTuple):
    """
    Currents (mA) and positions (ticks) of CMD_GET_CURR_AND_MEAS.

    ``shaft`` is None when decoded with the legacy-bug layout, which loses it (§8.1).
    """

    current1: int
    current2: int
    motor1: int
    motor2: int
    shaft: int | None


def _expect(frame: Frame, command: int, payload_len: int | None) -> None:
    if frame.command != command:
        raise ProtocolError(f'expected a reply to command {command}, got command '
                            f'{frame.command} from ID {frame.device_id}')
    if payload_len is not None and len(frame.payload) != payload_len:
        raise ProtocolError(f'reply to command {command} must carry {payload_len} bytes, '
                            f'got {len(frame.payload)}')


_U_3H = struct.Struct('>3h')
_U_2H = struct.Struct('>2h')
_U_5H = struct.Struct('>5h')


def decode_ping(frame: Frame) -> int:
    """
    Check a ping reply ``:: ID 02 00 00`` and return the replying ID.

    A v7.1+ ping carries a 4-byte serial number; it is accepted and ignored here.
    """
    _expect(frame, Command.PING, None)
    if len(frame.payload) not in (0, 4):
        raise ProtocolError(f'ping reply must carry 0 or 4 bytes, got {len(frame.payload)}')
    return frame.device_id


def decode_ack(frame: Frame, command: int | None = None) -> bool:
    """
    Return True for ACK_OK, False for ACK_ERROR.

    Accepts the legacy v6 form ``:: ID 02 v v`` (§1.4) and, when ``command`` is given, the v7
    form ``:: ID 03 CMD 01 CHK`` as well.  Note that a v6 ACK_ERROR and a ping reply are the
    same bytes.

    Parameters
    ----------
    frame : Frame
        The reply.
    command : int, optional
        The command that was acknowledged, to accept a v7 echo ACK.

    """
    if command is not None and frame.command == command and command not in (ACK_OK, ACK_ERROR):
        if len(frame.payload) != 1:
            raise ProtocolError(f'v7 ACK must carry 1 byte, got {len(frame.payload)}')
        return frame.payload[0] == ACK_OK
    if frame.command in (ACK_OK, ACK_ERROR) and not frame.payload:
        return frame.command == ACK_OK
    raise ProtocolError(f'not an ACK: command {frame.command}, payload {frame.payload.hex()}')


def decode_get_activate(frame: Frame) -> bool:
    """
    Return True if the reply to CMD_GET_ACTIVATE says the motors are on.

    Only 0x03 and 0x00 are valid masks (API7 rule, §2).
    """
    _expect(frame, Command.GET_ACTIVATE, 1)
    mask = frame.payload[0]
    if mask not in (0x00, 0x03):
        raise ProtocolError(f'activation mask must be 0x00 or 0x03, got {mask:#04x}')
    return mask == 0x03


def decode_measurements(frame: Frame) -> Measurements:
    """Return the three positions (wire ticks) of a CMD_GET_MEASUREMENTS reply (LEN 8)."""
    _expect(frame, Command.GET_MEASUREMENTS, 6)
    return Measurements._make(_U_3H.unpack(frame.payload))


def decode_currents(frame: Frame) -> MotorPair:
    """Return the two motor currents (mA) of a CMD_GET_CURRENTS reply."""
    _expect(frame, Command.GET_CURRENTS, 4)
    return MotorPair._make(_U_2H.unpack(frame.payload))


def decode_inputs(frame: Frame) -> MotorPair:
    """
    Return the two motor references (wire ticks) of a CMD_GET_INPUTS reply.

    On FW-ADV these read back with the opposite sign of what was set (§3.5).
    """
    _expect(frame, Command.GET_INPUTS, 4)
    return MotorPair._make(_U_2H.unpack(frame.payload))


def decode_curr_and_meas(frame: Frame) -> CurrentsAndMeasurements:
    """Decode CMD_GET_CURR_AND_MEAS with the intended layout (c1, c2, p1, p2, p3), §2."""
    _expect(frame, Command.GET_CURR_AND_MEAS, 10)
    return CurrentsAndMeasurements._make(_U_5H.unpack(frame.payload))


def decode_curr_and_meas_legacy(frame: Frame) -> CurrentsAndMeasurements:
    """
    Decode CMD_GET_CURR_AND_MEAS as NMMI v6 firmware really lays it out (§8.1).

    The firmware writes position i at body offset ``(i << 2) + 5``: motor 1 at payload[4:6],
    motor 2 at payload[8:10]; payload[6:8] is uninitialised and the shaft is lost (None).
    """
    _expect(frame, Command.GET_CURR_AND_MEAS, 10)
    c1, c2, p1, _garbage, p2 = _U_5H.unpack(frame.payload)
    return CurrentsAndMeasurements(c1, c2, p1, p2, None)


def decode_set_inputs_ack(frame: Frame) -> bool:
    """
    Accept a reply to CMD_SET_INPUTS_ACK (firmware >= 6.2 / v7).

    qbAPI-ROS accepts any valid packet with that command; a one-byte payload is read as an ACK
    value, no payload as OK.
    """
    _expect(frame, Command.SET_INPUTS_ACK, None)
    if frame.payload:
        return frame.payload[0] == ACK_OK
    return True


# --------------------------------------------------------------------- parameter list §4.1

@dataclasses.dataclass(frozen=True, slots=True)
class ParamEntry:
    """
    One parameter slot of the list (§4.1).

    Attributes
    ----------
    index : int
        1-based parameter index.
    data_type : ParamType
        Slot data type.
    values : tuple
        The values, in wire units (ticks, mA, raw floats).
    label : str
        ASCII label; FLAG labels carry the current choice (e.g. ``'4 - Startup Activation: NO'``).
    menu : int | None
        For FLAG slots, the byte after the label: which menu string applies (1-based).

    """

    index: int
    data_type: ParamType
    values: tuple
    label: str
    menu: int | None = None


@dataclasses.dataclass(frozen=True, slots=True)
class ParamList:
    """
    A decoded parameter list (reply to CMD_GET_PARAM_LIST index 0).

    Attributes
    ----------
    device_id : int
        Header ID byte.
    num_params : int
        NUM_OF_PARAMS (13 on v6 qbmove).
    entries : dict
        Index -> ``ParamEntry``.
    menus : tuple of str
        The menu strings after the slots.
    length_byte : int
        The LEN byte as received (wrong on purpose for long packets, §1.5).

    """

    device_id: int
    num_params: int
    entries: dict[int, ParamEntry]
    menus: tuple[str, ...]
    length_byte: int

    def values(self, index: int) -> tuple:
        """Return the values of parameter ``index``."""
        try:
            return self.entries[index].values
        except KeyError:
            raise ProtocolError(f'parameter {index} not in the list') from None

    @property
    def resolutions(self) -> tuple[int, int, int]:
        """Per-sensor resolution shifts (param 7)."""
        return tuple(int(v) for v in self.values(Param.RESOLUTION))  # type: ignore[return-value]

    @property
    def position_limits(self) -> tuple[int, int, int, int]:
        """[inf1, sup1, inf2, sup2] in wire ticks (param 11)."""
        return tuple(int(v) for v in self.values(Param.POS_LIMITS))  # type: ignore[return-value]

    @property
    def control_mode(self) -> int:
        """Control mode (param 6): 0 position ... 5 deflection+current (§3.6)."""
        return int(self.values(Param.CONTROL_MODE)[0])


_PARAM_SLOT = 50
_MENU_SLOT = 150


def _cstring(data: bytes, start: int, limit: int) -> tuple[str, int]:
    end = data.find(b'\x00', start, limit)
    if end < 0:
        end = limit
    return data[start:end].decode('ascii', errors='replace'), end


def decode_param_list(data: bytes | bytearray) -> ParamList:
    """
    Decode the reply to CMD_GET_PARAM_LIST (index 0) from the raw bytes read until silence.

    The LEN byte and the checksum of this long packet are wrong by construction (§1.5: LEN is
    ``total & 0xFF``, the checksum covers ``(total - 1) & 0xFF`` bytes), so neither is checked,
    as no official host checks them; the layout is (§4.1): body[0] = CMD, body[1] =
    NUM_OF_PARAMS, a 50-byte slot per parameter from body[2], menu strings in 150-byte slots
    after the parameter slots, the checksum last.

    Parameters
    ----------
    data : bytes-like
        Everything read, starting at the ``::`` header (leading garbage before it is skipped).

    """
    data = bytes(data)
    start = data.find(HEADER)
    if start < 0 or len(data) - start < 6:
        raise ProtocolError('no parameter list header in the data')
    device_id, length_byte = data[start + 2], data[start + 3]
    body = data[start + 4:]
    if body[0] != Command.GET_PARAM_LIST:
        raise ProtocolError(f'expected command 12, got {body[0]}')
    num_params = body[1]
    if num_params < 1 or len(body) < 2 + _PARAM_SLOT * num_params:
        raise ProtocolError(f'parameter list of {num_params} entries truncated at '
                            f'{len(body)} bytes')
    entries = {}
    for p in range(1, num_params + 1):
        base = 2 + _PARAM_SLOT * (p - 1)
        limit = base + _PARAM_SLOT
        try:
            ptype = ParamType(body[base])
        except ValueError:
            raise ProtocolError(f'parameter {p} has unknown type {body[base]}') from None
        count = body[base + 1]
        if ptype == ParamType.STRING:
            label, _ = _cstring(body, base + 2, limit)
            entries[p] = ParamEntry(p, ptype, (), label)
            continue
        fmt = f'>{count}{_TYPE_FORMAT[ptype]}'
        size = struct.calcsize(fmt)
        if base + 2 + size > limit:
            raise ProtocolError(f'parameter {p} values overflow its slot')
        values = struct.unpack_from(fmt, body, base + 2)
        label, end = _cstring(body, base + 2 + size, limit)
        menu = body[end + 1] if ptype == ParamType.FLAG and end + 1 < limit else None
        entries[p] = ParamEntry(p, ptype, values, label, menu)
    menus = []
    offset = 2 + _PARAM_SLOT * num_params
    while offset + 1 < len(body) - 1:
        text, _ = _cstring(body, offset, min(offset + _MENU_SLOT, len(body) - 1))
        if text:
            menus.append(text)
        offset += _MENU_SLOT
    return ParamList(device_id, num_params, entries, tuple(menus), length_byte)


# ------------------------------------------------------------------------ info string §4.3

@dataclasses.dataclass(frozen=True, slots=True)
class DeviceInfo:
    """
    Fields parsed from the get-info text (§4.3).

    Attributes
    ----------
    text : str
        The raw text.
    firmware_version : str | None
        E.g. ``'QBADV v6.1.2'``.
    device_id : int | None
        ``ID: n``.
    max_stiffness : int
        ``Max stiffness: N`` in wire ticks (3000 when absent, as ROS does, §3.4).
    motor_enabled : bool | None
        ``Motor enabled: YES|NO``.
    resolutions : tuple of int
        ``Sensor resolution:`` lines (empty when absent).
    position_limits : tuple of int
        (inf1, sup1, inf2, sup2) in wire ticks (empty when absent).
    current_limit : int | None
        ``Current limit: n`` in mA.
    voltage_mv : int | None
        ``Voltage (mV): n``.
    fields : dict
        Every ``key: value`` line, keys as printed.

    """

    text: str
    firmware_version: str | None
    device_id: int | None
    max_stiffness: int
    motor_enabled: bool | None
    resolutions: tuple[int, ...]
    position_limits: tuple[int, ...]
    current_limit: int | None
    voltage_mv: int | None
    fields: dict[str, str]


_RE_MAX_STIFF = re.compile(r'Max stiffness: (-?\d+)')
_RE_FW = re.compile(r'Firmware version: (.+?)\.?\r?$', re.M)
_RE_LIMIT = re.compile(r'Position limit motor (\d): inf -> (-?\d+)\s+sup -> (-?\d+)')


def parse_info(text: str | bytes) -> DeviceInfo:
    """
    Parse the get-info text of a v6 board (§4.3).

    Parameters
    ----------
    text : str or bytes
        The unframed ASCII reply (CRLF lines), as read until silence.

    """
    if isinstance(text, (bytes, bytearray)):
        text = bytes(text).decode('ascii', errors='replace')
    fields: dict[str, str] = {}
    for line in text.splitlines():
        key, sep, value = line.partition(':')
        if sep and key.strip() and key.strip() not in fields:
            fields[key.strip()] = value.strip()

    def as_int(key: str) -> int | None:
        try:
            return int(fields[key])
        except (KeyError, ValueError):
            return None

    match = _RE_MAX_STIFF.search(text)
    max_stiffness = int(match.group(1)) if match else 3000
    match = _RE_FW.search(text)
    firmware = match.group(1).strip() if match else None
    enabled = fields.get('Motor enabled')
    resolutions: tuple[int, ...] = ()
    block = re.search(r'Sensor resolution:\r?\n((?:\d+ -> -?\d+\r?\n?)+)', text)
    if block:
        resolutions = tuple(int(v) for v in re.findall(r'\d+ -> (-?\d+)', block.group(1)))
    limits: list[int] = []
    for _motor, low, high in sorted(_RE_LIMIT.findall(text)):
        limits += [int(low), int(high)]
    return DeviceInfo(
        text=text, firmware_version=firmware, device_id=as_int('ID'),
        max_stiffness=max_stiffness,
        motor_enabled=None if enabled is None else enabled.upper() == 'YES',
        resolutions=resolutions, position_limits=tuple(limits),
        current_limit=as_int('Current limit'), voltage_mv=as_int('Voltage (mV)'),
        fields=fields)


# --------------------------------------------------------------------------- units §3.1/3.3

#: pi / 2**(15 - r) for every resolution shift r = 0..15 (§3.1), looked up per board and cycle.
_RAD_PER_TICK = tuple(math.pi / float(1 << (15 - r)) for r in range(16))


def _check_resolution(resolution: int) -> None:
    if not 0 <= int(resolution) <= 15:
        raise ValueError(f'resolution must be in 0..15, got {resolution}')


def rad_per_tick(resolution: int = 1) -> float:
    """
    Return the angle of one wire tick, pi / 2**(15 - resolution) rad (§3.1).

    Parameters
    ----------
    resolution : int
        The sensor's resolution shift (param 7), default 1 (pi/16384 rad/tick).

    """
    _check_resolution(resolution)
    return _RAD_PER_TICK[int(resolution)]


def ticks_to_rad(ticks: int | npt.ArrayLike, resolution: int | npt.ArrayLike = 1
                 ) -> float | npt.NDArray[np.float64]:
    """
    Convert wire ticks to rad (§3.1).

    Parameters
    ----------
    ticks : int or array_like
        Wire ticks (int16).
    resolution : int or array_like
        Resolution shift(s), broadcast against ``ticks`` (e.g. one per sensor).

    """
    # Python scalars first: the driver converts every reading of every cycle this way, and
    # np.ndim costs more than the conversion itself.
    if type(resolution) is int and 0 <= resolution <= 15 and type(ticks) in (int, float):
        return ticks * _RAD_PER_TICK[resolution]
    if np.ndim(ticks) == 0 and np.ndim(resolution) == 0:
        return float(ticks) * rad_per_tick(int(resolution))
    res = np.asarray(resolution, dtype=np.int64)
    if np.any((res < 0) | (res > 15)):
        raise ValueError(f'resolution must be in 0..15, got {resolution}')
    return np.asarray(ticks, dtype=np.float64) * (np.pi / np.exp2(15 - res))


def rad_to_ticks(angle: float | npt.ArrayLike, resolution: int | npt.ArrayLike = 1
                 ) -> int | npt.NDArray[np.int64]:
    """
    Convert rad to the nearest wire tick (§3.1); raises ValueError outside int16 or for NaN.

    Parameters
    ----------
    angle : float or array_like
        Angle(s) [rad].
    resolution : int or array_like
        Resolution shift(s).

    """
    scalar = type(angle) in (int, float) and type(resolution) is int
    if scalar or (np.ndim(angle) == 0 and np.ndim(resolution) == 0):
        value = float(angle) / rad_per_tick(resolution if scalar else int(resolution))
        if not math.isfinite(value):
            raise ValueError(f'angle must be finite, got {angle}')
        ticks = round(value)
        if not -32768 <= ticks <= 32767:
            raise ValueError(f'angle {angle} rad is outside the int16 tick range at '
                             f'resolution {resolution}')
        return ticks
    res = np.asarray(resolution, dtype=np.int64)
    if np.any((res < 0) | (res > 15)):
        raise ValueError(f'resolution must be in 0..15, got {resolution}')
    value = np.asarray(angle, dtype=np.float64) / (np.pi / np.exp2(15 - res))
    if not np.all(np.isfinite(value)):
        raise ValueError(f'angle must be finite, got {angle}')
    ticks = np.rint(value)
    if np.any((ticks < -32768) | (ticks > 32767)):
        raise ValueError(f'angle {angle} rad is outside the int16 tick range')
    return ticks.astype(np.int64)


def ma_to_amp(milliamps: int | npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Convert motor current from mA (wire) to A (§3.3)."""
    if type(milliamps) is int:
        return milliamps * 0.001
    if np.ndim(milliamps) == 0:
        return float(milliamps) * 0.001
    return np.asarray(milliamps, dtype=np.float64) * 0.001


def amp_to_ma(amps: float | npt.ArrayLike) -> int | npt.NDArray[np.int64]:
    """Convert current from A to the nearest mA (int16 range checked)."""
    if np.ndim(amps) == 0:
        value = float(amps) * 1000.0
        if not math.isfinite(value) or not -32768 <= round(value) <= 32767:
            raise ValueError(f'amps must be finite and within int16 mA, got {amps}')
        return round(value)
    value = np.rint(np.asarray(amps, dtype=np.float64) * 1000.0)
    if not np.all(np.isfinite(value)) or np.any(np.abs(value) > 32767):
        raise ValueError('amps must be finite and within int16 mA')
    return value.astype(np.int64)


# -------------------------------------------------------------------- one board's codec

@dataclasses.dataclass(frozen=True)
class BoardCodec:
    """
    Units of one board: its encoder resolutions and motor limits, ticks <-> SI in one place.

    Built from the board's parameter list (``from_param_list``, read at configure) and the
    driver's motor limits; the bus converts every reading and every reference of the board
    through it.  Scalar Python arithmetic: it runs per board and cycle.

    Parameters
    ----------
    motor_limits : tuple of float
        (low, high) clamp of every motor reference [rad], low < high.
    resolutions : tuple of int
        Resolution shifts 0..15 of motor 1, motor 2 and the shaft (param 7, §3.1).

    """

    motor_limits: tuple[float, float]
    resolutions: tuple[int, int, int] = (1, 1, 1)

    def __post_init__(self) -> None:
        limits = tuple(float(v) for v in self.motor_limits)
        if len(limits) != 2 or not all(math.isfinite(v) for v in limits) \
                or not limits[0] < limits[1]:
            raise ValueError(f'motor_limits must be finite (low, high) with low < high [rad], '
                             f'got {self.motor_limits!r}')
        resolutions = tuple(int(r) for r in self.resolutions)
        if len(resolutions) != 3:
            raise ValueError(f'resolutions must be 3 shifts (motor 1, motor 2, shaft), got '
                             f'{self.resolutions!r}')
        for resolution in resolutions:
            _check_resolution(resolution)
        object.__setattr__(self, 'motor_limits', limits)
        object.__setattr__(self, 'resolutions', resolutions)

    @classmethod
    def from_param_list(cls, params: ParamList, motor_limits: tuple[float, float]
                        ) -> BoardCodec:
        """
        Return the codec of the board that sent ``params`` (its resolutions, param 7).

        Parameters
        ----------
        params : ParamList
            The board's decoded parameter list.
        motor_limits : tuple of float
            (low, high) motor reference clamp [rad].

        Raises
        ------
        ProtocolError
            The list holds no valid resolutions.

        """
        try:
            return cls(motor_limits, params.resolutions)
        except ValueError as error:
            raise ProtocolError(f'parameter list of ID {params.device_id}: {error}') from None

    def clamp(self, motor1: float, motor2: float) -> tuple[float, float, int]:
        """
        Return both motor references clamped into ``motor_limits`` and how many were clamped.

        Parameters
        ----------
        motor1, motor2 : float
            References [rad]; NaN passes through unclamped (and uncounted).

        Returns
        -------
        tuple
            (motor1 [rad], motor2 [rad], number clamped 0..2).

        """
        low, high = self.motor_limits
        motor1, motor2 = float(motor1), float(motor2)
        clamped = 0
        if motor1 < low or motor1 > high:
            motor1 = low if motor1 < low else high
            clamped += 1
        if motor2 < low or motor2 > high:
            motor2 = low if motor2 < low else high
            clamped += 1
        return motor1, motor2, clamped

    def reference_ticks(self, motor1: float, motor2: float) -> tuple[int, int, int]:
        """
        Return the wire ticks of two motor references after ``clamp``.

        Parameters
        ----------
        motor1, motor2 : float
            References [rad], finite (``rad_to_ticks`` refuses NaN).

        Returns
        -------
        tuple of int
            (ticks of motor 1, ticks of motor 2, number of references clamped).

        """
        motor1, motor2, clamped = self.clamp(motor1, motor2)
        res = self.resolutions
        return rad_to_ticks(motor1, res[0]), rad_to_ticks(motor2, res[1]), clamped

    def positions(self, ticks: Sequence[int]) -> tuple[float, float, float]:
        """Return motor 1, motor 2 and shaft positions [rad] from their wire ticks (§3.1)."""
        res = self.resolutions
        return (ticks_to_rad(ticks[0], res[0]), ticks_to_rad(ticks[1], res[1]),
                ticks_to_rad(ticks[2], res[2]))

    @staticmethod
    def currents(milliamps: Sequence[int]) -> tuple[float, float]:
        """Return the two motor currents [A] from their wire mA (§3.3)."""
        return ma_to_amp(milliamps[0]), ma_to_amp(milliamps[1])

    def position_limits(self, ticks: Sequence[int]) -> tuple[float, float, float, float]:
        """Return param 11's (inf1, sup1, inf2, sup2) [rad] from wire ticks (§3.2)."""
        r1, r2 = self.resolutions[0], self.resolutions[1]
        return (float(ticks_to_rad(ticks[0], r1)), float(ticks_to_rad(ticks[1], r1)),
                float(ticks_to_rad(ticks[2], r2)), float(ticks_to_rad(ticks[3], r2)))

    def max_stiffness(self, ticks: int) -> float:
        """Return get-info's maximum co-contraction [rad] from wire ticks of motor 1 (§3.4)."""
        return float(ticks_to_rad(ticks, self.resolutions[0]))
