"""Stamps as integer nanoseconds, seconds since the first stamp (core/timebase.py)."""

import numpy as np
import pytest

from vsa_ros.core.timebase import RelativeTime, stamp_nanoseconds

EPOCH_NS = 1_734_000_000_123_456_789


def test_stamp_nanoseconds_is_exact_at_epoch_scale():
    assert stamp_nanoseconds(1_734_000_000, 123_456_789) == EPOCH_NS
    # The float-seconds route loses the last digits there.
    assert int((1_734_000_000 + 123_456_789e-9) * 1e9) != EPOCH_NS


def test_periodic_epoch_stamps_give_periodic_relative_seconds():
    clock = RelativeTime()
    times = np.array([clock.seconds(EPOCH_NS + k * 10_000_000) for k in range(100_000)])
    assert times[0] == 0.0 and clock.origin_ns == EPOCH_NS
    # Every difference of one period is 10 ms to far better than a nanosecond (1000 s long),
    # where float seconds at epoch scale are off by up to 0.24 us.
    np.testing.assert_allclose(np.diff(times), 0.01, rtol=0, atol=1e-12)
    epoch_seconds = (EPOCH_NS + np.arange(100) * 10_000_000) * 1e-9
    assert np.max(np.abs(np.diff(epoch_seconds) - 0.01)) > 1e-8


def test_older_stamps_are_negative_and_reset_starts_again():
    clock = RelativeTime()
    assert clock.seconds(EPOCH_NS) == 0.0
    assert clock.seconds(EPOCH_NS - 1_500_000_000) == -1.5
    clock.reset()
    assert clock.seconds(5) == 0.0 and clock.seconds(1_000_000_005) == 1.0


@pytest.mark.parametrize('bad', [1.5, 'x', None])
def test_non_integer_stamps_are_refused(bad):
    with pytest.raises(TypeError, match='stamp_ns'):
        RelativeTime().seconds(bad)
