"""
The issue's Fig. 5 / Fig. 6 results on a simulated board, against the simulator's true state.

A QbmovePhysics board (asymmetric springs, shaft friction and stiction, motor servos, noisy
filtered currents, 12-bit encoders) is stepped directly at the driver's 100 Hz; the controller's
learning path (``ObservedJoint``: quasi-static gate, stiffness observer from encoders and currents
only, LWPR residual on the static prior) sees only what the driver would publish. Tracking errors
are measured against the simulator's true shaft position and true joint stiffness (eq. 5 with
its real springs), which the learner never sees.
"""

import copy
import math

import numpy as np
import pytest

from vsa_ros.core.joint_learner import JointLearner, load_observer_state, save_joint
from vsa_ros.core.lwpr import LWPR
from vsa_ros.io.bags import BagWriter, make_typestore
from vsa_ros.sim.actuator_rig import ActuatorRig
from vsa_ros.tools import relearn

#: Patterns 1-5 with 10 deg steps held 0.4 s (68 s per pass) to keep the test short.
PATTERNS = {'step_duration': 0.4, 'step_deg': 10.0}
JS = 'sensor_msgs/msg/JointState'


@pytest.fixture(scope='module')
def trained():
    """Return a rig after two passes of the training patterns with online learning."""
    rig = ActuatorRig(asymmetry=0.15, seed=1)
    rig.train(**PATTERNS)
    rig.train(**PATTERNS)
    return rig


@pytest.mark.slow
def test_fig5_learned_feed_forward_beats_the_static_model_on_an_asymmetric_board(trained):
    rig = copy.deepcopy(trained)
    assert rig.joint.learner.stats.learned > 200
    static = JointLearner()  # eq. (4)-(5), symmetric nominal springs
    static_run = rig.track(static)
    learned_run = rig.track(rig.joint.learner)
    position_static, stiffness_static = static_run.position_rms, static_run.stiffness_rms
    position_learned, stiffness_learned = learned_run.position_rms, learned_run.stiffness_rms
    print(f'\nFig. 5: position RMS static {position_static * 1e3:.2f} mrad, learned '
          f'{position_learned * 1e3:.2f} mrad; stiffness RMS static {stiffness_static:.3f}, '
          f'learned {stiffness_learned:.3f} N*m/rad')
    assert position_learned <= 1.2 * position_static
    assert stiffness_learned <= 0.5 * stiffness_static
    # The 15 % stiffer spring is what the static model misses (eq. 5 with nominal springs).
    assert stiffness_static > 0.2


@pytest.mark.slow
def test_fig6_incremental_learning_recovers_after_a_spring_changes(trained):
    rig = copy.deepcopy(trained)
    before = rig.track(rig.joint.learner).stiffness_rms
    rig.change_spring(1, 0.7)  # 30 % softer spring 2
    changed = rig.track(rig.joint.learner).stiffness_rms
    after = []
    for _ in range(4):
        rig.train(**PATTERNS)
        after.append(rig.track(rig.joint.learner).stiffness_rms)
        if after[-1] <= 1.2 * before:
            break
    print(f'\nFig. 6: stiffness RMS before {before:.3f}, after the change {changed:.3f}, after '
          f'each learning pass {[round(e, 3) for e in after]} N*m/rad')
    assert changed > 2.0 * before
    assert after[-1] <= 1.2 * before
    assert len(after) <= 4


def serialized(rows):
    store = make_typestore([JS])
    types = store.types
    payloads = []
    for t, q1, q2, x, i1, i2 in rows:
        sec = int(math.floor(t))
        msg = types[JS](
            header=types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](
                    sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999999999)),
                frame_id=''),
            name=['j1_motor1', 'j1_motor2', 'j1_shaft'],
            position=np.array([q1, q2, x]), velocity=np.array([], dtype=np.float64),
            effort=np.array([i1, i2, np.nan]))
        payloads.append(bytes(store.serialize_cdr(msg, JS)))
    return payloads


@pytest.mark.slow
def test_bag_replay_relearn_recovers_after_a_spring_changes(trained, tmp_path):
    rig = copy.deepcopy(trained)
    before = rig.track(rig.joint.learner).stiffness_rms
    model = tmp_path / 'j1.lwpr'
    save_joint(model, rig.joint)
    rig.change_spring(1, 0.7)
    rows = []
    for _ in range(2):  # recorded, not learned online
        rig.train(**PATTERNS, learn=False, record=rows)
    changed = rig.track(rig.joint.learner).stiffness_rms
    bag = tmp_path / 'after_change'
    with BagWriter(bag) as writer:
        writer.add_topic('/joint_states', JS)
        for row, data in zip(rows, serialized(rows)):
            writer.write('/joint_states', int(row[0] * 1e9), data)
    assert relearn.main([str(bag), '--model', str(model), '--quiet']) == 0
    # What the controller does at start: load the model and the observer tables beside it.
    rig.joint.learner.replace_model(LWPR.load(model))
    assert load_observer_state(model, rig.joint.observer)
    rig.joint.refresh_prior()
    relearned = rig.track(rig.joint.learner).stiffness_rms
    print(f'\nbag replay: stiffness RMS before {before:.3f}, after the change {changed:.3f}, '
          f'after vsa_relearn {relearned:.3f} N*m/rad')
    assert changed > 2.0 * before
    assert relearned <= 1.2 * before
