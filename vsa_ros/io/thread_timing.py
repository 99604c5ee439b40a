"""
Timing of the threads that pace serial traffic (the driver's bus loop, the simulated wire).

Linux lets a normal thread's sleeps and timed waits end up to 50 us late (its timer slack), so
that the kernel can batch wake-ups.  A 2 ms bus cycle of 2 Mbaud round trips (about 100 us
each) cannot afford that on every wait.
"""

import ctypes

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
