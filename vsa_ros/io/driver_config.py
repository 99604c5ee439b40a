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
from vsa_ros.core.parameter_spec import check_settings, setting
from vsa_ros.core.qbmove_model import MOTOR_LIMIT
from vsa_ros.io.thread_timing import check_cpu_affinity

__all__ = [
    'DriverConfig', 'default_joint_names', 'MAX_WATCHDOG',
]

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

    Each field is one ROS parameter of the node (vsa_ros/nodes/parameters.py declares them from
    the fields' ``Setting``); the bus and its worker read everything they need from here.
    ``joint_names`` empty means ``qbmove<ID>``; joint state names are ``<name>_motor1``,
    ``<name>_motor2``, ``<name>_shaft`` with ``joint_naming`` 'vsa_ros', or qbrobotics'
    ``<name>_motor_1_joint``, ``<name>_motor_2_joint``, ``<name>_shaft_joint``.
    ``autostart`` is read by the node only.

    """

    port: str = setting(
        description='Serial port path or pyserial URL of the bus (e.g. /dev/ttyUSB0, a '
                    'simulator pty). Required: no default.', kind='string',
        required='give the serial port path, e.g. --ros-args -p port:=/dev/ttyUSB0 (or a '
                 "simulator's pty path)")
    device_ids: tuple[int, ...] = setting(
        (1,), 'Board IDs on the bus (1..255, unique), in cycle order.')
    baudrate: int = setting(
        2_000_000, 'Line speed; v6 boards run at 2000000 (qbmove-protocol.md §3.8).',
        unit='baud', bounds=(9600, 12_000_000))
    joint_names: tuple[str, ...] = setting(
        (), 'One name per board; joints are <name>_motor1, <name>_motor2, <name>_shaft. Unset '
            'or empty: qbmove<ID>.', kind='string_array', unset=True)
    joint_naming: str = setting(
        DEFAULT_SCHEME, "Joint names: 'vsa_ros' (<name>_motor1, ...) or 'qbrobotics' "
                        '(<name>_motor_1_joint, <name>_motor_2_joint, <name>_shaft_joint, as '
                        "qbrobotics' driver). motor_commands are accepted in both.")
    rate: float = setting(
        100.0, 'Bus cycle and joint_states rate.', unit='Hz', bounds=(0.1, 2000.0))
    timeout: float = setting(
        0.01, 'Reply timeout per request attempt (§10: 5-20 ms for v6 boards).', unit='s',
        bounds=(0.0005, 1.0))
    retries: int = setting(
        2, 'Extra attempts after a failed request (2 = 3 attempts, as API7).', bounds=(0, 10))
    motor_limits: tuple[float, float] = setting(
        (-MOTOR_LIMIT, MOTOR_LIMIT),
        '[low, high] motor reference limits; commands are clamped to them (firmware default '
        f'+-{MOTOR_LIMIT} rad, §3.2).', unit='rad', bounds=(-_MAX_LIMIT, _MAX_LIMIT))
    read_currents: bool = setting(
        True, 'Read motor currents every cycle (published as motor effort [A]).')
    combined_read: bool = setting(
        False, 'Read currents and positions with one CMD 134 instead of CMD 133 + 132; NMMI '
               'v6 firmware lays CMD 134 out wrongly (§8.1).')
    power_on_activate: bool = setting(
        True, 'Power the motors on lifecycle activate (they go off on deactivate); false: only '
              '~/activate powers them.')
    watchdog: float = setting(
        0.5, 'Firmware watchdog: motors switch off after this long without traffic; 0 disables '
             '(§3.7); else at least 3 cycle periods.', unit='s', bounds=(0.0, MAX_WATCHDOG))
    use_ack: bool = setting(
        False, 'Send CMD_SET_INPUTS_ACK and wait for its reply (firmware >= 6.2 only).')
    reconnect_period: float = setting(
        0.5, 'Time between attempts to reopen a lost port or to probe a silent board.',
        unit='s', bounds=(0.01, 60.0))
    diagnostics_period: float = setting(
        1.0, 'Time between /diagnostics messages.', unit='s', bounds=(0.05, 60.0))
    cpu_affinity: tuple[int, ...] = setting(
        (), 'CPUs to pin the bus thread to (e.g. [3], an isolated core). Unset or empty: not '
            'pinned.', kind='integer_array', unset=True)
    autostart: bool = setting(
        False, 'Configure and activate at start without a lifecycle manager, retrying '
               'configure every reconnect_period until the port and a board answer.')

    def __post_init__(self) -> None:
        if not isinstance(self.port, str) or not self.port.strip():
            raise ValueError('port is required: give the serial port path, e.g. '
                             "port:=/dev/ttyUSB0 (or a simulator's pty path)")
        check_settings(self)
        ids = tuple(self.device_ids)
        if not ids:
            raise ValueError('device_ids must list at least one board ID')
        for device_id in ids:
            if isinstance(device_id, bool) or not isinstance(device_id, int):
                raise TypeError(f'device_ids must be ints, got {device_id!r}')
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
        if 0.0 < self.watchdog < 3.0 / self.rate:
            # The cycle is the only traffic that feeds the firmware watchdog (§3.7).
            raise ValueError(f'watchdog must be 0 (off) or at least 3 cycle periods '
                             f'({3.0 / self.rate:g} s at rate {self.rate:g} Hz), '
                             f'got {self.watchdog}')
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
