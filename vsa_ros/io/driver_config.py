"""
Configuration of the qbmove driver, validated once, without ROS or serial imports.

The node turns its ROS parameters into a ``DriverConfig``; the bus and the tests build one
directly.  Every check names the parameter it refuses, so the node can report it verbatim.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

from vsa_ros.core.joint_naming import check_scheme, DEFAULT_SCHEME
from vsa_ros.core.names import check_identifier
from vsa_ros.io.thread_timing import check_cpu_affinity

__all__ = [
    'DEFAULT_MOTOR_LIMIT', 'DriverConfig', 'default_joint_names', 'MAX_WATCHDOG',
]

#: Firmware default software limit of each motor, +-30000 internal ticks = +-164.8 deg
#: (qbmove-protocol.md §3.2, §7 "Ranges").
DEFAULT_MOTOR_LIMIT = 2.876
#: Longest firmware watchdog period: 500 cs (§2 CMD_SET_WATCHDOG, qbAPI ``wdt_cs/2``).
MAX_WATCHDOG = 5.0
# One wire tick at resolution 0 is pi/32768 rad; at the default resolution 1 the int16 wire
# value covers +-2 pi (§3.1).  Limits beyond one turn make no sense for a qbmove.
_MAX_LIMIT = math.pi


def default_joint_names(device_ids: Sequence[int]) -> tuple[str, ...]:
    """
    Return the default board names ``qbmove<ID>``.

    Parameters
    ----------
    device_ids : sequence of int
        Board IDs in bus order.

    """
    return tuple(f'qbmove{int(i)}' for i in device_ids)


@dataclasses.dataclass(frozen=True)
class DriverConfig:
    """
    Validated settings of one ``qbmove_driver`` (one serial port, several boards).

    Attributes
    ----------
    port : str
        Serial port path or pyserial URL (``/dev/ttyUSB0``, a pty path, ``loop://``). Required.
    baudrate : int
        Line speed [baud]; 2 000 000 for v6 boards (§3.8).
    device_ids : tuple of int
        Board IDs 1..255 on the bus, unique (ID 0 is broadcast, §2 note).
    joint_names : tuple of str
        One name per board; joint state names are ``<name>_motor1``, ``<name>_motor2``,
        ``<name>_shaft``.  Empty means ``qbmove<ID>``.
    joint_naming : str
        ``'vsa_ros'`` (the names above) or ``'qbrobotics'`` (``<name>_motor_1_joint``,
        ``<name>_motor_2_joint``, ``<name>_shaft_joint``, as qbrobotics' driver names them).
    rate : float
        Bus cycle rate [Hz]: set inputs and read every board once per cycle.
    timeout : float
        Per-request reply timeout [s] (§10: 5-20 ms for v6 boards).
    retries : int
        Extra attempts after a failed request (2 = the 3 attempts of API7, §3.9).
    motor_limits : tuple of float
        (low, high) motor reference limits [rad]; commands are clamped to them.
    read_currents : bool
        Read motor currents each cycle (published as motor effort [A]).
    combined_read : bool
        Use CMD 134 (currents and positions in one reply) instead of CMD 133 + 132; NMMI v6
        firmware lays CMD 134 out wrongly (§8.1), so the default is two requests.
    power_on_activate : bool
        Power the motors when the lifecycle node is activated (they are always switched off on
        deactivate); with False only the ``~/activate`` service powers them.
    watchdog : float
        Firmware watchdog period [s], 0..5, 0 disables it (§3.7); set at configure.
    use_ack : bool
        Send CMD_SET_INPUTS_ACK (firmware >= 6.2) and wait for its reply instead of the
        unanswered CMD_SET_INPUTS (§2, §3.10).
    reconnect_period : float
        Seconds between attempts to reopen a lost port or to poll a board that stopped
        answering.
    diagnostics_period : float
        Seconds between ``/diagnostics`` messages.
    cpu_affinity : tuple of int
        CPUs the bus thread is pinned to; empty: not pinned.

    """

    port: str
    device_ids: tuple[int, ...]
    baudrate: int = 2_000_000
    joint_names: tuple[str, ...] = ()
    joint_naming: str = DEFAULT_SCHEME
    rate: float = 100.0
    timeout: float = 0.01
    retries: int = 2
    motor_limits: tuple[float, float] = (-DEFAULT_MOTOR_LIMIT, DEFAULT_MOTOR_LIMIT)
    read_currents: bool = True
    combined_read: bool = False
    power_on_activate: bool = True
    watchdog: float = 0.5
    use_ack: bool = False
    reconnect_period: float = 0.5
    diagnostics_period: float = 1.0
    cpu_affinity: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.port, str) or not self.port.strip():
            raise ValueError('port is required: give the serial port path, e.g. '
                             "port:=/dev/ttyUSB0 (or a simulator's pty path)")
        _check_int('baudrate', self.baudrate)
        if self.baudrate <= 0:
            raise ValueError(f'baudrate must be positive, got {self.baudrate}')
        ids = tuple(self.device_ids)
        if not ids:
            raise ValueError('device_ids must list at least one board ID')
        for device_id in ids:
            _check_int('device_ids', device_id)
            if not 1 <= device_id <= 255:
                raise ValueError(f'device_ids must be in 1..255 (0 is broadcast), '
                                 f'got {device_id}')
        if len(set(ids)) != len(ids):
            raise ValueError(f'device_ids must be unique, got {list(ids)}')
        object.__setattr__(self, 'device_ids', tuple(int(i) for i in ids))
        names = tuple(self.joint_names) or default_joint_names(ids)
        if len(names) != len(ids):
            raise ValueError(f'joint_names must have one name per device ID ({len(ids)}), '
                             f'got {len(names)}')
        for name in names:
            check_identifier(name, 'joint_names entries')
        if len(set(names)) != len(names):
            raise ValueError(f'joint_names must be unique, got {list(names)}')
        object.__setattr__(self, 'joint_names', names)
        check_scheme(self.joint_naming)
        _check_range('rate', self.rate, 0.1, 2000.0)
        _check_range('timeout', self.timeout, 0.0005, 1.0)
        _check_int('retries', self.retries)
        if not 0 <= self.retries <= 10:
            raise ValueError(f'retries must be in 0..10, got {self.retries}')
        limits = tuple(float(v) for v in self.motor_limits)
        if len(limits) != 2:
            raise ValueError(f'motor_limits must be [low, high] in rad, got {list(limits)}')
        low, high = limits
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ValueError(f'motor_limits must be finite, got {list(limits)}')
        if not -_MAX_LIMIT <= low < high <= _MAX_LIMIT:
            raise ValueError(f'motor_limits must satisfy -pi <= low < high <= pi rad, '
                             f'got {list(limits)}')
        object.__setattr__(self, 'motor_limits', limits)
        for flag in ('read_currents', 'combined_read', 'power_on_activate', 'use_ack'):
            if not isinstance(getattr(self, flag), bool):
                raise TypeError(f'{flag} must be a bool, got {getattr(self, flag)!r}')
        _check_range('watchdog', self.watchdog, 0.0, MAX_WATCHDOG)
        if 0.0 < self.watchdog < 3.0 / self.rate:
            # The cycle is the only traffic that feeds the firmware watchdog (§3.7).
            raise ValueError(f'watchdog must be 0 (off) or at least 3 cycle periods '
                             f'({3.0 / self.rate:g} s at rate {self.rate:g} Hz), '
                             f'got {self.watchdog}')
        _check_range('reconnect_period', self.reconnect_period, 0.01, 60.0)
        _check_range('diagnostics_period', self.diagnostics_period, 0.05, 60.0)
        object.__setattr__(self, 'cpu_affinity', check_cpu_affinity(self.cpu_affinity))

    @property
    def attempts(self) -> int:
        """Total attempts per request (1 + retries)."""
        return 1 + self.retries

    @property
    def period(self) -> float:
        """Bus cycle period [s]."""
        return 1.0 / self.rate

    @property
    def watchdog_centiseconds(self) -> int:
        """Return the watchdog period [cs], rounded to the 2-cs steps the firmware takes (§2)."""
        return 2 * round(self.watchdog * 50.0)


def _check_int(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f'{name} must be an int, got {value!r}')


def _check_range(name: str, value: object, low: float, high: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f'{name} must be a number, got {value!r}')
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f'{name} must be in [{low}, {high}], got {value}')
