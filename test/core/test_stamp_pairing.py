"""Stamp pairing of wrench and pose samples (core/stamp_pairing.py), without ROS."""

import numpy as np
import pytest

from vsa_ros.core.estimation import OnlineStiffnessEstimator
from vsa_ros.core.stamp_pairing import pair_by_stamp, StampSynchroniser


class Recorder:
    """A synchroniser feeding a real estimator, with its drops counted by reason."""

    def __init__(self, tolerance=0.002, stale_timeout=1.0):
        self.estimator = OnlineStiffnessEstimator(window=None)
        self.drops = []
        self.sync = StampSynchroniser(self.estimator, tolerance, stale_timeout,
                                      on_drop=lambda *drop: self.drops.append(drop))

    def pair(self, stamp, x=0.0, f=0.0, pose_stamp=None):
        self.sync.offer('wrench', stamp, [f, 0.0])
        self.sync.offer('pose', stamp if pose_stamp is None else pose_stamp, [x, 0.0])

    def reasons(self):
        return [reason for reason, _, _ in self.drops]

    def stamps(self):
        return list(self.estimator._stamps)


def test_pairs_nearest_partner_within_tolerance_stamped_with_the_later_stamp():
    r = Recorder()
    r.sync.offer('pose', 0.0, [0.1, 0.2])
    r.sync.offer('pose', 0.0015, [0.3, 0.4])
    r.sync.offer('wrench', 0.001, [5.0, 6.0])   # 1.0 ms from the first, 0.5 ms from the second
    assert r.sync.n_paired == 1
    assert r.stamps() == [0.0015]
    assert list(r.estimator._positions) == [(0.3, 0.4)]
    assert list(r.estimator._forces) == [(5.0, 6.0)]
    # The older pose lost to a later one: dropped as unpaired, not kept waiting.
    assert r.drops == [('unpaired', 'pose', 'a later message paired instead')]


def test_message_without_partner_in_tolerance_waits_then_expires():
    r = Recorder()
    r.sync.offer('wrench', 0.0, [1.0, 0.0])
    r.sync.offer('pose', 0.003, [0.1, 0.0])     # 3 ms > 2 ms: no pair, the wrench expires
    assert r.sync.n_paired == 0
    assert r.drops == [('unpaired', 'wrench', 'no partner within pairing_tolerance')]
    r.sync.offer('wrench', 0.004, [1.0, 0.0])
    assert r.sync.n_paired == 1 and r.stamps() == [0.004]


def test_nan_future_and_stale_are_dropped_and_nothing_paired():
    r = Recorder(stale_timeout=1.0)
    r.sync.offer('wrench', 0.0, [np.nan, 0.0])
    r.sync.offer('wrench', 5.0, [1.0, 0.0], now=3.0)      # 2 s ahead of the clock
    r.pair(10.0)                                           # no clock: no future check
    r.sync.offer('pose', 8.5, [0.0, 0.0])                  # 1.5 s older than the stream
    assert r.reasons() == ['nan', 'future', 'stale']
    assert r.sync.n_paired == 1 and r.stamps() == [10.0]


def test_a_single_late_message_is_dropped_and_the_stream_goes_on():
    r = Recorder()
    for k in range(5):
        r.pair(0.01 * k)
    r.sync.offer('wrench', 0.025, [1.0, 0.0])   # older than the stream: held back
    assert r.drops == []
    r.pair(0.05)                                  # the stream goes on: it was late
    assert r.reasons() == ['out_of_order']
    assert r.sync.n_paired == 6


def test_one_pair_stamped_ahead_is_discarded_when_three_messages_agree():
    r = Recorder()
    for k in range(3):
        r.pair(0.01 * k)
    r.pair(0.5)                # one pair stamped ahead of its stream
    for k in range(3, 6):      # the stream goes on where it was
        r.pair(0.01 * k)
    # The pair at 0.5 s was taken out (a 'future' drop); the held messages were used.
    assert r.reasons() == ['future']
    assert r.stamps() == pytest.approx([0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    assert r.sync.n_paired == 6


def test_reset_forgets_the_streams_and_the_count():
    r = Recorder()
    r.pair(100.0)
    r.estimator.reset()
    r.sync.reset()
    assert r.sync.n_paired == 0
    r.pair(1.0)     # would be stale against the old stream
    assert r.drops == [] and r.stamps() == [1.0]


def test_partner_buffer_is_bounded():
    estimator = OnlineStiffnessEstimator(window=None)
    drops = []
    sync = StampSynchroniser(estimator, 0.002, 10.0, on_drop=lambda *d: drops.append(d),
                             buffer=3)
    for k in range(5):
        sync.offer('wrench', 0.0001 * k, [1.0, 0.0])
    assert drops == [('unpaired', 'wrench', 'partner buffer full')] * 2


@pytest.mark.parametrize('kwargs, name', [
    ({'tolerance': -1.0}, 'tolerance'), ({'stale_timeout': 0.0}, 'stale_timeout'),
    ({'buffer': 0}, 'buffer'), ({'reanchor': 0}, 'reanchor')])
def test_bad_settings_are_refused_by_name(kwargs, name):
    settings = {'tolerance': 0.002, 'stale_timeout': 1.0, **kwargs}
    with pytest.raises(ValueError, match=name):
        StampSynchroniser(OnlineStiffnessEstimator(), **settings)


def test_unknown_stream_is_refused():
    sync = StampSynchroniser(OnlineStiffnessEstimator(), 0.002, 1.0)
    with pytest.raises(ValueError, match='stream'):
        sync.offer('twist', 0.0, [0.0, 0.0])


def test_pair_by_stamp_takes_the_nearest_wrench_per_pose_within_tolerance():
    poses = np.array([[0.0030, 3.0, 30.0], [0.0, 1.0, 10.0], [0.0100, 4.0, 40.0]])  # unsorted
    wrenches = np.array([[0.0011, -1.0, -10.0], [0.0025, -2.0, -20.0]])
    times, positions, forces = pair_by_stamp(poses, wrenches)
    # t = 0 -> 0.0011 (1.1 ms); t = 3 ms -> 2.5 ms (0.5 ms); t = 10 ms: nearest 7.5 ms away.
    assert times.tolist() == [0.0, 0.0030]
    assert positions.tolist() == [[1.0, 10.0], [3.0, 30.0]]
    assert forces.tolist() == [[-1.0, -10.0], [-2.0, -20.0]]


def test_pair_by_stamp_with_one_wrench_or_none():
    poses = np.array([[0.0, 1.0, 2.0], [0.001, 3.0, 4.0], [0.1, 5.0, 6.0]])
    times, positions, forces = pair_by_stamp(poses, np.array([[0.0005, 7.0, 8.0]]))
    assert times.tolist() == [0.0, 0.001]
    assert forces.tolist() == [[7.0, 8.0], [7.0, 8.0]]
    times, positions, forces = pair_by_stamp(poses, np.zeros((0, 3)))
    assert times.shape == (0,) and positions.shape == (0, 2) and forces.shape == (0, 2)
    with pytest.raises(ValueError, match='wrenches must have shape'):
        pair_by_stamp(poses, np.zeros((2, 2)))
