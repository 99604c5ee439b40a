"""
The learner's branch tolerance near q1 - q2 = 0 (joint_learner.py, "Branch"; issue 15 test gap).

Samples a little on the other side of q1 = q2 (encoder noise at zero preset) are learned; beyond
``branch_tolerance`` they are the other branch of eq. 5 and are not.  A planted change of the
comparison or the tolerance survived the suite before.
"""

import pytest

from vsa_ros.core.joint_learner import JointLearner


@pytest.mark.parametrize('difference, learned', [
    (0.05, True), (0.0, True), (-0.005, True), (-0.019, True),
    (-0.021, False), (-0.039, False), (-0.3, False),
])
def test_default_tolerance_of_0_02_rad(difference, learned):
    learner = JointLearner()
    assert learner.branch_tolerance == 0.02
    result = learner.learn(0.3, 4.0, 0.3 + difference / 2, 0.3 - difference / 2)
    assert result.learned is learned
    assert result.reason == ('learned' if learned else 'opposite branch')
    assert (learner.num_rfs > 0) is learned


@pytest.mark.parametrize('difference, learned', [(0.001, True), (-0.001, False)])
def test_zero_tolerance_learns_only_q1_at_least_q2(difference, learned):
    learner = JointLearner(branch_tolerance=0.0)
    assert learner.learn(0.3, 4.0, 0.3 + difference / 2, 0.3 - difference / 2).learned is learned


def test_exactly_minus_the_tolerance_is_still_learned():
    # "Below -branch_tolerance" is the other branch; 0.0 - 0.02 == -0.02 exactly in floats.
    assert JointLearner().learn(0.01, 4.0, 0.0, 0.02).learned
    assert not JointLearner().learn(0.01, 4.0, 0.0, 0.0201).learned
