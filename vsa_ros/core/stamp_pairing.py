"""
Pairing of wrench and pose samples by stamp, for the stiffness estimate (method.md 16-18).

Two forms of one job: :class:`StampSynchroniser` pairs messages as they arrive (the
stiffness_estimator node), with the drop rules below; :func:`pair_by_stamp` pairs two recorded
arrays at once (the demo's re-estimate of its recorded perturbation).

Streaming drop rules (reason names as counted by the node):

- ``nan``: the value contains NaN or inf;
- ``future``: the stamp is more than ``stale_timeout`` ahead of the clock (not checked without a
  clock), or a paired sample was stamped after messages that showed its stream went on earlier;
- ``stale``: the stamp is more than ``stale_timeout`` older than the newest stamp admitted on
  either stream: old relative to the stream itself, not to the clock, so a lagging subscriber
  keeps its data;
- ``out_of_order``: older than the previous message on the same stream or than the last paired
  sample, by less than ``stale_timeout``.  Such messages are held back first: when ``reanchor``
  of them in a row are in order among themselves, the stamp they are behind was the odd one (a
  single pair stamped ahead of its stream), so the samples stamped after the first held message
  are discarded (counted as ``future``) and the held messages are used; a message in order with
  the stream instead ends the hold and the held ones count as ``out_of_order``;
- ``unpaired``: no partner within ``tolerance`` arrived in time.
"""

from __future__ import annotations

from collections import deque
import math
from typing import Callable, Protocol

import numpy as np
import numpy.typing as npt

STREAMS = ('wrench', 'pose')


class PairedSampleSink(Protocol):
    """What receives the paired samples: OnlineStiffnessEstimator's interface."""

    @property
    def last_stamp(self) -> float:
        """Return the newest stored sample's stamp [s] (-inf without samples)."""

    def add(self, position: npt.ArrayLike, force: npt.ArrayLike,
            stamp: float | None = None) -> None:
        """Store one sample; raise ValueError (nothing stored) if it cannot be."""

    def discard_newer_than(self, stamp: float) -> int:
        """Remove the samples stamped after ``stamp`` [s]; return how many."""


#: Called with (reason, stream, detail) for every dropped message.
DropCallback = Callable[[str, str, str], None]
_Entry = tuple[float, np.ndarray]


class StampSynchroniser:
    """
    Pair wrench and pose messages by nearest stamp as they arrive; feed the pairs to a sink.

    Both streams are assumed in stamp order; the rules of the module docstring handle the
    exceptions.  A paired sample is stamped with the later of its two stamps.

    Parameters
    ----------
    sink : PairedSampleSink
        Receives ``add(position, force, stamp=...)`` per pair (an OnlineStiffnessEstimator).
    tolerance : float
        Largest stamp difference of a pair [s], >= 0.
    stale_timeout : float
        Staleness and clock-ahead limit [s], > 0.
    on_drop : callable, optional
        Called with (reason, stream, detail) for each dropped message.
    buffer : int, default 200
        Unpaired messages kept per stream while waiting for a partner.
    reanchor : int, default 3
        Held messages in a row, in order among themselves but older than the stream, that show
        the stream's newest stamp was the wrong one.

    """

    def __init__(self, sink: PairedSampleSink, tolerance: float, stale_timeout: float,
                 on_drop: DropCallback | None = None, buffer: int = 200,
                 reanchor: int = 3) -> None:
        if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance)
                and tolerance >= 0.0):
            raise ValueError(f'tolerance must be a finite time >= 0 [s], got {tolerance!r}')
        if not (isinstance(stale_timeout, (int, float)) and math.isfinite(stale_timeout)
                and stale_timeout > 0.0):
            raise ValueError(f'stale_timeout must be a finite time > 0 [s], got '
                             f'{stale_timeout!r}')
        if not isinstance(buffer, int) or buffer < 1:
            raise ValueError(f'buffer must be an int >= 1, got {buffer!r}')
        if not isinstance(reanchor, int) or reanchor < 1:
            raise ValueError(f'reanchor must be an int >= 1, got {reanchor!r}')
        self._sink = sink
        self.tolerance = float(tolerance)
        self.stale_timeout = float(stale_timeout)
        self._on_drop = on_drop
        self.buffer = buffer
        self.reanchor = reanchor
        #: Pairs handed to the sink and still held there.
        self.n_paired = 0
        self.reset()

    def reset(self) -> None:
        """Forget the waiting and held messages, the stream stamps and the pair count."""
        self._waiting: dict[str, deque[_Entry]] = {name: deque() for name in STREAMS}
        self._last_stamp = dict.fromkeys(STREAMS, -math.inf)
        self._last_paired = -math.inf
        self._held: dict[str, list[_Entry]] = {name: [] for name in STREAMS}
        self.n_paired = 0

    def offer(self, stream: str, stamp: float, value: npt.ArrayLike,
              now: float | None = None) -> None:
        """
        Take one message: pair it, keep it waiting, hold it back or drop it.

        Parameters
        ----------
        stream : {'wrench', 'pose'}
            Which stream the message is on.
        stamp : float
            Its stamp [s] (any origin, the same for both streams and ``now``).
        value : array_like, shape (2,)
            Force applied to the end effector [N] (wrench) or its position [m] (pose).
        now : float, optional
            The clock [s] on the stamps' time base; None when there is none yet (sim time
            before the first /clock message), which skips the ``future`` check.

        """
        if stream not in STREAMS:
            raise ValueError(f'stream must be one of {STREAMS}, got {stream!r}')
        value = np.asarray(value, dtype=float)
        if self._admit(stream, stamp, value, now):
            self._pair(stream, stamp, value)

    def _drop(self, reason: str, stream: str, detail: str) -> None:
        if self._on_drop is not None:
            self._on_drop(reason, stream, detail)

    def _admit(self, stream: str, stamp: float, value: np.ndarray, now: float | None) -> bool:
        if not np.all(np.isfinite(value)):
            self._drop('nan', stream, 'NaN or inf value')
            return False
        timeout = self.stale_timeout
        if now is not None and stamp > now + timeout:
            self._drop('future', stream, f'stamp is {stamp - now:.3f} s ahead of the clock')
            return False
        # Old relative to the stream, not to the clock: a lagging subscriber keeps its data.
        newest = max(self._last_stamp.values())
        if stamp < newest - timeout:
            self._drop('stale', stream, f'stamp is {newest - stamp:.3f} s older than the newest '
                       f'received')
            return False
        if stamp < self._last_stamp[stream] or stamp < self._last_paired:
            held = self._held[stream]
            if held and stamp < held[-1][0]:
                self._drop('out_of_order', stream,
                           f'stamp {self._last_stamp[stream] - stamp:.6f} s older than the '
                           f'last one')
                return False
            held.append((stamp, value))
            if len(held) >= self.reanchor:
                self._reanchor(stream, now)
            return False
        for _ in self._held[stream]:   # the stream went on past them: they were late
            self._drop('out_of_order', stream, 'older than the stream')
        self._held[stream].clear()
        self._last_stamp[stream] = stamp
        return True

    def _reanchor(self, stream: str, now: float | None) -> None:
        # reanchor messages in a row agree that the stream's newest stamp was wrong: discard
        # what was stamped after the first of them and use them, and the other stream's held
        # messages, in stamp order.
        cut = self._held[stream][0][0]
        removed = self._sink.discard_newer_than(cut)
        self.n_paired -= removed
        for _ in range(removed):
            self._drop('future', stream, f'stamped after {cut:.6f} s, the stream it is ahead '
                       'of went on earlier')
        for partners in self._waiting.values():
            while partners and partners[-1][0] > cut:
                partners.pop()
        held = sorted(((stamp, name, value) for name in STREAMS
                       for stamp, value in self._held[name]), key=lambda item: item[0])
        self._held = {name: [] for name in STREAMS}
        self._last_stamp = dict.fromkeys(STREAMS, -math.inf)
        self._last_paired = self._sink.last_stamp
        for stamp, name, value in held:
            if self._admit(name, stamp, value, now):
                self._pair(name, stamp, value)

    def _pair(self, stream: str, stamp: float, value: np.ndarray) -> None:
        partner_stream = 'pose' if stream == 'wrench' else 'wrench'
        own, other = self._waiting[stream], self._waiting[partner_stream]
        tolerance = self.tolerance
        # Partners older than this message by more than the tolerance can no longer pair
        # (both streams are in order): expire them.
        while other and other[0][0] < stamp - tolerance:
            other.popleft()
            self._drop('unpaired', partner_stream, 'no partner within pairing_tolerance')
        best = None
        for index, (other_stamp, _) in enumerate(other):
            if abs(other_stamp - stamp) <= tolerance and (
                    best is None or abs(other_stamp - stamp) < abs(other[best][0] - stamp)):
                best = index
        if best is None:
            own.append((stamp, value))
            while len(own) > self.buffer:
                own.popleft()
                self._drop('unpaired', stream, 'partner buffer full')
            return
        other_stamp, other_value = other[best]
        for _ in range(best):
            other.popleft()
            self._drop('unpaired', partner_stream, 'a later message paired instead')
        other.popleft()
        force, position = (value, other_value) if stream == 'wrench' else (other_value, value)
        sample_stamp = max(stamp, other_stamp)
        try:
            self._sink.add(position, force, stamp=sample_stamp)
        except ValueError as exc:
            self._drop('out_of_order', stream, str(exc))
            return
        self._last_paired = sample_stamp
        self.n_paired += 1


def pair_by_stamp(poses: npt.ArrayLike, wrenches: npt.ArrayLike, tolerance: float = 0.002
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Pair recorded pose rows (t, x, y) with wrench rows (t, fx, fy) by nearest stamp.

    Each pose takes the wrench nearest in stamp (a wrench may serve several poses); poses with
    no wrench within ``tolerance`` are left out.  The batch counterpart of
    :class:`StampSynchroniser`, for data recorded in full (no arrival order to respect).

    Parameters
    ----------
    poses : array_like, shape (N, 3)
        Rows of stamp [s], x [m], y [m], in any order.
    wrenches : array_like, shape (M, 3)
        Rows of stamp [s], fx [N], fy [N], in any order.
    tolerance : float, default 0.002
        Largest stamp difference of a pair [s].

    Returns
    -------
    times : ndarray, shape (n,)
        The poses' stamps [s], ascending.
    positions : ndarray, shape (n, 2)
    forces : ndarray, shape (n, 2)

    """
    poses = np.asarray(poses, dtype=float)
    wrenches = np.asarray(wrenches, dtype=float)
    if len(poses) == 0 or len(wrenches) == 0:
        return np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2))
    for name, rows in (('poses', poses), ('wrenches', wrenches)):
        if rows.ndim != 2 or rows.shape[1] != 3:
            raise ValueError(f'{name} must have shape (N, 3) (stamp and two values), got '
                             f'{rows.shape}')
    poses = poses[np.argsort(poses[:, 0])]
    wrenches = wrenches[np.argsort(wrenches[:, 0])]
    index = np.clip(np.searchsorted(wrenches[:, 0], poses[:, 0]), 1, len(wrenches) - 1)
    before = index - 1
    nearer = np.where(np.abs(wrenches[before, 0] - poses[:, 0])
                      <= np.abs(wrenches[index, 0] - poses[:, 0]), before, index)
    if len(wrenches) == 1:
        nearer = np.zeros(len(poses), dtype=int)
    keep = np.abs(wrenches[nearer, 0] - poses[:, 0]) <= tolerance
    return poses[keep, 0], poses[keep, 1:3], wrenches[nearer[keep], 1:3]
