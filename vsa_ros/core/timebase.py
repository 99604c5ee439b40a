"""
Stamps as integer nanoseconds, and seconds relative to a first stamp.

Real recordings are stamped at epoch scale (about 1.7e9 s). A float64 holds such a time to only
about 0.24 us, so float-seconds arithmetic on raw stamps rounds: ``t - window + 1e-9`` at
t = 1.7e9 s is off by more than its nanosecond of slack, and a window that should hold a sample
exactly ``window`` old does not (issue 16: the quasi-static gate then admitted nothing). Stamps are
therefore kept as integers [ns] wherever they are compared, and handed to the float-time core as
seconds since the first stamp, where a float is exact to well below a nanosecond for days.
"""

from __future__ import annotations

NS_PER_S = 1_000_000_000


def stamp_nanoseconds(sec: int, nanosec: int) -> int:
    """
    Return a (sec, nanosec) stamp as integer nanoseconds.

    Parameters
    ----------
    sec : int
        Whole seconds [s] (may be negative).
    nanosec : int
        Nanoseconds [ns], 0 <= nanosec < 1e9.

    """
    return int(sec) * NS_PER_S + int(nanosec)


class RelativeTime:
    """
    Seconds since the first stamp seen, computed exactly from integer nanoseconds.

    The first call of :meth:`seconds` fixes the origin; later stamps (also older ones) are
    measured from it, so the differences the core takes between two samples are the exact
    integer differences rounded once.

    """

    def __init__(self) -> None:
        #: The first stamp [ns], None until one was seen.
        self.origin_ns: int | None = None

    def reset(self) -> None:
        """Forget the origin (the next stamp becomes time 0)."""
        self.origin_ns = None

    def seconds(self, stamp_ns: int) -> float:
        """
        Return ``stamp_ns`` as seconds since the origin [s] (the first stamp is 0.0).

        Parameters
        ----------
        stamp_ns : int
            Stamp [ns], any scale (epoch or simulation time).

        """
        if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, int):
            try:
                value = int(stamp_ns)
            except (TypeError, ValueError):
                raise TypeError(f'stamp_ns must be an integer [ns], got '
                                f'{type(stamp_ns).__name__}') from None
            if value != stamp_ns:
                raise TypeError(f'stamp_ns must be an integer [ns], got {stamp_ns!r}')
            stamp_ns = value
        if self.origin_ns is None:
            self.origin_ns = stamp_ns
        return (stamp_ns - self.origin_ns) / NS_PER_S
