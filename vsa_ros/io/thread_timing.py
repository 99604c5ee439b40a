"""
Timing and placement of the threads that pace serial traffic (bus loop, simulated wire).

Linux lets a normal thread's sleeps and timed waits end up to 50 us late (its timer slack), so
that the kernel can batch wake-ups.  A 2 ms bus cycle of 2 Mbaud round trips (about 100 us
each) cannot afford that on every wait.  Every round trip also wakes a thread that sleeps on
the reply; on a virtual machine, waking one on an idle CPU costs tens of microseconds more
than on a busy one, which pinning the bus thread (``cpu_affinity``) can avoid.
"""

import ctypes
import os
from typing import Sequence

_PR_SET_TIMERSLACK = 29


def reduce_timer_slack(slack_ns: int = 1000) -> bool:
    """
    Set the calling thread's timer slack [ns]; return whether the kernel accepted it.

    Best effort: on systems without prctl (not Linux) nothing changes and False is returned.
    """
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, slack_ns, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def check_cpu_affinity(cpus: Sequence[int]) -> tuple[int, ...]:
    """
    Return ``cpus`` as a sorted tuple, or raise ValueError naming the CPUs this process may use.

    Empty means "no pinning" and is always valid.
    """
    if isinstance(cpus, (str, bytes)) or not all(
            isinstance(c, int) and not isinstance(c, bool) for c in cpus):
        raise ValueError(f'cpu_affinity must list CPU numbers (ints), got {cpus!r}')
    chosen = tuple(sorted(set(cpus)))
    if not chosen:
        return chosen
    if not hasattr(os, 'sched_setaffinity'):
        raise ValueError('cpu_affinity needs Linux (os.sched_setaffinity); leave it empty')
    allowed = os.sched_getaffinity(0)
    outside = [c for c in chosen if c not in allowed]
    if outside:
        raise ValueError(f'cpu_affinity lists CPU(s) {outside} this process may not run on; '
                         f'allowed: {sorted(allowed)}')
    return chosen


def pin_current_thread(cpus: Sequence[int]) -> None:
    """Restrict the calling thread (not its process) to ``cpus``; empty leaves it alone."""
    if cpus:
        os.sched_setaffinity(0, cpus)     # pid 0: the calling thread on Linux
