"""In-process tests of the stiffness_estimator node: synthetic wrench and pose in, K_c out."""

import math
import time

from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker
from vsa_interfaces.msg import CartesianStiffness

from vsa_test_support import spinning, wait_for

from vsa_ros.nodes.conversions import (
    make_cartesian_stiffness,
    make_pose,
    make_wrench,
    seconds_to_stamp,
)
from vsa_ros.nodes.stiffness_estimator_node import (
    LATCHED_QOS, StiffnessEstimatorNode)

K_TRUE = np.array([[300.0, 40.0], [40.0, 120.0]])
EQUILIBRIUM = np.array([0.10, 0.30])
BIAS = np.array([0.2, -0.1])
K_COMMANDED = np.array([[310.0, 0.0], [0.0, 110.0]])


class Harness:
    """Publishers of wrench, pose and commanded stiffness; recorders of the node's outputs."""

    def __init__(self, context, executor, publisher_qos=1000, **overrides):
        params = {'min_samples': 20, 'publish_rate': 20.0, 'pairing_tolerance': 0.0005,
                  'stale_timeout': 5.0}
        params.update(overrides)
        self.node = StiffnessEstimatorNode(
            context=context,
            parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        self.io = Node('estimator_test_io', context=context)
        self.wrench_pub = self.io.create_publisher(WrenchStamped, 'wrench', publisher_qos)
        self.pose_pub = self.io.create_publisher(PoseStamped, 'pose', publisher_qos)
        self.commanded_pub = self.io.create_publisher(CartesianStiffness,
                                                      'commanded_stiffness', LATCHED_QOS)
        self.estimates = []
        self.markers = []
        self.io.create_subscription(CartesianStiffness, 'estimated_stiffness',
                                    self.estimates.append, 100)
        self.io.create_subscription(Marker, 'estimated_stiffness_marker', self.markers.append, 100)
        self.reset_client = self.io.create_client(Trigger, 'stiffness_estimator/reset')
        executor.add_node(self.node)
        executor.add_node(self.io)
        assert wait_for(lambda: self.wrench_pub.get_subscription_count() >= 1
                        and self.pose_pub.get_subscription_count() >= 1
                        and self.commanded_pub.get_subscription_count() >= 1, 30.0), (
            'estimator not discovered: subscriptions on wrench/pose/commanded_stiffness = '
            f'{self.wrench_pub.get_subscription_count()}/{self.pose_pub.get_subscription_count()}/'
            f'{self.commanded_pub.get_subscription_count()}')

    def now(self):
        return self.node.get_clock().now().nanoseconds * 1e-9

    def publish(self, stamp, position, force):
        ros_stamp = seconds_to_stamp(stamp)
        self.pose_pub.publish(make_pose(ros_stamp, 'base', position))
        self.wrench_pub.publish(make_wrench(ros_stamp, 'base', force))

    def publish_in_turn(self, stamp, position=None, force=None):
        """Publish pose then wrench, each only after the node has taken the previous one."""
        ros_stamp = seconds_to_stamp(stamp)
        for topic, value in (('pose', position), ('wrench', force)):
            if value is None:
                continue
            count = self.node.received[topic]
            if topic == 'pose':
                self.pose_pub.publish(make_pose(ros_stamp, 'base', value))
            else:
                self.wrench_pub.publish(make_wrench(ros_stamp, 'base', value))
            assert wait_for(lambda: self.node.received[topic] == count + 1, 5.0)

    def publish_synthetic(self, n, seed=0, start=None, noise=0.02):
        rng = np.random.default_rng(seed)
        start = self.now() if start is None else start
        for i in range(n):
            dx = rng.uniform(-0.015, 0.015, size=2)
            force = K_TRUE @ dx + BIAS + rng.normal(0.0, noise, size=2)
            self.publish(start + 0.002 * i, EQUILIBRIUM + dx, force)
            if i % 10 == 9:
                time.sleep(0.01)  # about the sensor's own rate, 1 kHz
        return start + 0.002 * (n - 1)


def major_axis_angle(k):
    """Major-axis angle of a symmetric 2x2 matrix, closed form 0.5 atan2(2 k12, k11 - k22)."""
    return 0.5 * math.atan2(2.0 * k[0, 1], k[0, 0] - k[1, 1])


def test_estimate_from_synthetic_wrench_and_pose(ros_context, ros_executor):
    harness = Harness(ros_context, ros_executor)
    with spinning(ros_executor):
        harness.commanded_pub.publish(make_cartesian_stiffness(
            seconds_to_stamp(harness.now()), 'base', K_COMMANDED, 'commanded'))
        assert wait_for(lambda: harness.node._commanded is not None)
        harness.publish_synthetic(300)
        assert wait_for(lambda: any(m.n_samples == 300 for m in harness.estimates))
        assert wait_for(lambda: {m.ns for m in harness.markers} >= {'estimated', 'commanded'})
    final = [m for m in harness.estimates if m.n_samples == 300][-1]
    assert final.source == 'estimated'
    # 300 samples, 1.5 cm excitation, 0.02 N noise: standard errors about 0.5 N/m, so 2 % is
    # a loose bound that still catches a wrong sign, a missing bias or a mispairing.
    estimate = np.array([[final.k11, final.k12], [final.k12, final.k22]])
    np.testing.assert_allclose(estimate, K_TRUE, atol=0.02 * 300.0)
    assert 0.0 < final.std_k11 < 2.0 and 0.0 < final.std_k22 < 2.0
    assert final.residual_rms == pytest.approx(0.02, rel=0.3)
    assert final.r_squared > 0.999
    assert 1.0 <= final.condition_number < 2.0
    expected_error = math.degrees(abs(major_axis_angle(K_TRUE) - major_axis_angle(K_COMMANDED)))
    assert final.orientation_error_deg == pytest.approx(expected_error, abs=0.3)
    assert harness.node.dropped == {'nan': 0, 'future': 0, 'stale': 0, 'out_of_order': 0,
                                    'unpaired': 0}
    marker = [m for m in harness.markers if m.ns == 'estimated'][-1]
    assert marker.type == Marker.CYLINDER
    # Diameter = 2 * largest principal stiffness * marker_scale (5e-4 m per N/m by default).
    largest = np.linalg.eigvalsh(K_TRUE)[-1]
    assert marker.scale.x == pytest.approx(2.0 * largest * 5e-4, rel=0.03)
    assert marker.pose.position.x == pytest.approx(EQUILIBRIUM[0], abs=0.002)


def test_best_effort_sensor_publishers_feed_an_estimate(ros_context, ros_executor):
    """F/T and mocap drivers publish with the sensor-data profile (best effort, depth 5)."""
    harness = Harness(ros_context, ros_executor, publisher_qos=qos_profile_sensor_data)
    with spinning(ros_executor):
        harness.publish_synthetic(300)  # stamped at the node clock: epoch scale
        assert wait_for(lambda: any(m.n_samples >= 250 for m in harness.estimates))
    final = [m for m in harness.estimates if m.n_samples >= 250][-1]
    estimate = np.array([[final.k11, final.k12], [final.k12, final.k22]])
    np.testing.assert_allclose(estimate, K_TRUE, atol=0.02 * 300.0)


#: A Marker display in RViz set to durability Transient Local: it matches only a latched
#: publisher (a volatile one is incompatible), and gets the publisher's last markers on joining.
RVIZ_LATCHED = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)


def test_markers_are_latched_for_an_rviz_started_late(ros_context, ros_executor):
    harness = Harness(ros_context, ros_executor)
    with spinning(ros_executor):
        harness.commanded_pub.publish(make_cartesian_stiffness(
            seconds_to_stamp(harness.now()), 'base', K_COMMANDED, 'commanded'))
        harness.publish_synthetic(100)
        assert wait_for(lambda: {m.ns for m in harness.markers} >= {'estimated', 'commanded'})
        late_markers = []
        late = Node('late_rviz', context=ros_context)
        late.create_subscription(Marker, 'estimated_stiffness_marker', late_markers.append,
                                 RVIZ_LATCHED)
        ros_executor.add_node(late)
        # Both ellipses arrive from the publisher's history (or the next timer tick).
        assert wait_for(lambda: {m.ns for m in late_markers} >= {'estimated', 'commanded'})


def test_nan_stale_out_of_order_and_unpaired_are_dropped_and_counted(ros_context, ros_executor):
    harness = Harness(ros_context, ros_executor)
    with spinning(ros_executor):
        t0 = harness.now()
        send = harness.publish_in_turn
        send(t0, EQUILIBRIUM, [1.0, 2.0])                       # good pair
        send(t0 + 0.01, EQUILIBRIUM, [math.nan, 2.0])           # NaN wrench
        send(t0 + 0.02, [math.inf, 0.3], [1.0, 2.0])            # inf pose
        send(t0 - 30.0, EQUILIBRIUM, [1.0, 2.0])                # stale (both)
        send(t0 + 30.0, EQUILIBRIUM, [1.0, 2.0])                # in the future (both)
        send(t0 + 0.03, EQUILIBRIUM, [1.0, 2.0])                # good pair
        send(t0 + 0.025, EQUILIBRIUM, [1.0, 2.0])               # out of order (both)
        send(t0 + 0.04, force=[1.0, 2.0])                       # wrench without pose
        send(t0 + 0.05, EQUILIBRIUM, [1.0, 2.0])                # good pair
    # The pose at 0.01 (its wrench was NaN), the wrench at 0.02 (its pose was inf) and the
    # lone wrench at 0.04 expire unpaired when later messages arrive.
    assert harness.node.dropped == {'nan': 2, 'future': 2, 'stale': 2, 'out_of_order': 2,
                                    'unpaired': 3}
    assert harness.node.n_paired == 3
    assert harness.node._estimator.n_samples == 3


def test_a_lagging_subscriber_keeps_its_data(ros_context, ros_executor):
    # Under load the node's callbacks run seconds behind the publisher: every stamp is 3 s older
    # than the node clock, beyond stale_timeout. Those are good samples (old only relative to
    # the clock, not to the stream) and must all be used.
    harness = Harness(ros_context, ros_executor, stale_timeout=1.0)
    with spinning(ros_executor):
        harness.publish_synthetic(300, start=harness.now() - 3.0)
        assert wait_for(lambda: any(m.n_samples == 300 for m in harness.estimates))
    assert harness.node.dropped == dict.fromkeys(
        ('nan', 'future', 'stale', 'out_of_order', 'unpaired'), 0)
    final = [m for m in harness.estimates if m.n_samples == 300][-1]
    estimate = np.array([[final.k11, final.k12], [final.k12, final.k22]])
    np.testing.assert_allclose(estimate, K_TRUE, atol=0.02 * 300.0)


def test_stale_is_relative_to_the_newest_stamp_of_either_topic(ros_context, ros_executor):
    harness = Harness(ros_context, ros_executor, stale_timeout=1.0)
    with spinning(ros_executor):
        t = harness.now() - 3.0   # a lagging stream, as above
        send = harness.publish_in_turn
        send(t, EQUILIBRIUM, [1.0, 2.0])                    # good pair
        send(t + 2.0, force=[1.0, 2.0])                     # the wrench stream runs ahead
        send(t + 0.5, position=EQUILIBRIUM)                 # 1.5 s behind it: stale
        send(t + 1.5, position=EQUILIBRIUM)                 # 0.5 s behind: kept (then unpaired)
        send(t + 1.2, position=EQUILIBRIUM)                 # 0.8 s behind but out of order
        send(t - 5.0, EQUILIBRIUM, [1.0, 2.0])              # far older than the stream: stale
        send(t + 2.01, EQUILIBRIUM, [1.0, 2.0])             # good pair
    # Unpaired: the lone wrench at t + 2 and the pose at t + 1.5, expired by the last pair.
    assert harness.node.dropped == {'nan': 0, 'future': 0, 'stale': 3, 'out_of_order': 1,
                                    'unpaired': 2}
    assert harness.node.n_paired == 2


def test_max_age_counts_from_the_newest_sample_not_the_clock(ros_context, ros_executor):
    # 300 samples 2 ms apart, all 3 s behind the clock; max_age 0.5 s keeps the newest 0.5 s
    # of them (251 samples at 2 ms), not none.
    harness = Harness(ros_context, ros_executor, stale_timeout=1.0, max_age=0.5)
    with spinning(ros_executor):
        harness.publish_synthetic(300, start=harness.now() - 3.0)
        assert wait_for(lambda: harness.node.n_paired == 300)
        assert wait_for(lambda: harness.estimates and 245 <= harness.estimates[-1].n_samples
                        <= 252)
    final = harness.estimates[-1]
    estimate = np.array([[final.k11, final.k12], [final.k12, final.k22]])
    np.testing.assert_allclose(estimate, K_TRUE, atol=0.03 * 300.0)


def test_sim_time_before_the_first_clock_message_checks_no_future(ros_context, ros_executor):
    # use_sim_time without /clock: the node clock reads 0, so wall-clock stamps are not
    # "in the future"; they pair as usual.
    harness = Harness(ros_context, ros_executor, use_sim_time=True)
    assert harness.node.get_clock().now().nanoseconds == 0
    with spinning(ros_executor):
        harness.publish_synthetic(100, start=time.time())
        assert wait_for(lambda: harness.node.n_paired == 100)
    assert harness.node.dropped['future'] == 0 and harness.node.dropped['stale'] == 0


def stamp_of(msg):
    """Return a message's header stamp [s]."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_reset_forgets_samples(ros_context, ros_executor):
    harness = Harness(ros_context, ros_executor)
    with spinning(ros_executor):
        # With a commanded matrix every timer tick publishes its marker: evidence of ticks.
        harness.commanded_pub.publish(make_cartesian_stiffness(
            seconds_to_stamp(harness.now()), 'base', K_COMMANDED, 'commanded'))
        last = harness.publish_synthetic(60, seed=2)
        assert wait_for(lambda: harness.node._estimator.n_samples == 60)
        assert wait_for(lambda: len(harness.estimates) > 0)
        assert harness.reset_client.wait_for_service(timeout_sec=5.0)
        future = harness.reset_client.call_async(Trigger.Request())
        assert wait_for(future.done)
        response = future.result()
        assert response.success and '60' in response.message
        assert harness.node._estimator.n_samples == 0
        reset_at = harness.now()   # every tick stamped later ran after the reset
        # Below min_samples after the reset: ticks (their markers, 0.1 s = two periods on)
        # publish no estimate.
        assert wait_for(lambda: any(m.ns == 'commanded' and stamp_of(m) > reset_at + 0.1
                                    for m in harness.markers))
        assert [m for m in harness.estimates if stamp_of(m) > reset_at] == []
        # Old stamps are accepted again after a reset (a replayed run starts over).
        harness.publish_synthetic(30, seed=3, start=last - 0.5)
        # Stamped after the reset: the first run's estimates passed through 30 samples too.
        assert wait_for(lambda: any(m.n_samples == 30 and stamp_of(m) > reset_at
                                    for m in harness.estimates))
    # Every estimate since the reset has at least min_samples (20), all of them new ones.
    since = [m.n_samples for m in harness.estimates if stamp_of(m) > reset_at]
    assert since and all(20 <= n <= 30 for n in since), since
    assert harness.node.dropped['out_of_order'] == 0


def test_parameters_are_validated(ros_context):
    with pytest.raises(ValueError, match='window'):
        StiffnessEstimatorNode(context=ros_context,
                               parameter_overrides=[Parameter('window', value=2),
                                                    Parameter('min_samples', value=3)])
    with pytest.raises(ValueError, match='loss'):
        StiffnessEstimatorNode(context=ros_context,
                               parameter_overrides=[Parameter('loss', value='bogus')])
    with pytest.raises(ValueError, match='equilibrium'):
        StiffnessEstimatorNode(context=ros_context,
                               parameter_overrides=[Parameter('equilibrium', value=[0.1])])
    with pytest.raises(InvalidParameterValueException):
        StiffnessEstimatorNode(context=ros_context,
                               parameter_overrides=[Parameter('publish_rate', value=-1.0)])
    node = StiffnessEstimatorNode(
        context=ros_context,
        parameter_overrides=[Parameter('equilibrium', value=[0.1, 0.3]),
                             Parameter('loss', value='huber')])
    try:
        np.testing.assert_array_equal(node._estimator.equilibrium, [0.1, 0.3])
        assert node.get_parameter('loss').value == 'huber'
        descriptor = node.describe_parameter('pairing_tolerance')
        assert descriptor.read_only and descriptor.description
    finally:
        node.destroy_node()


def test_reaction_wrench_is_negated_and_known_equilibrium_used(ros_context, ros_executor):
    # A sensor reporting the end effector's reaction on the tool gives -F; with
    # reaction_wrench the node negates it and still finds the positive spring K_TRUE.
    harness = Harness(ros_context, ros_executor, reaction_wrench=True,
                      equilibrium=list(EQUILIBRIUM))
    rng = np.random.default_rng(5)
    with spinning(ros_executor):
        start = harness.now()
        for i in range(200):
            dx = rng.uniform(-0.015, 0.015, size=2)
            reaction = -(K_TRUE @ dx + BIAS + rng.normal(0.0, 0.02, size=2))
            harness.publish(start + 0.002 * i, EQUILIBRIUM + dx, reaction)
            if i % 10 == 9:
                time.sleep(0.01)  # about the sensor's own rate, 1 kHz
        assert wait_for(lambda: any(m.n_samples == 200 for m in harness.estimates))
    final = [m for m in harness.estimates if m.n_samples == 200][-1]
    estimate = np.array([[final.k11, final.k12], [final.k12, final.k22]])
    np.testing.assert_allclose(estimate, K_TRUE, atol=0.02 * 300.0)
    # With the equilibrium known only the bias is fitted: it is recovered too.
    np.testing.assert_allclose(harness.node.last_estimate.bias, BIAS, atol=0.02)


# -- implausible estimates (issue 15, 7) -------------------------------------------------------

def publish_spring(harness, stiffness, n=200, seed=7, spread=(0.015, 0.015), spikes=()):
    """Publish n pairs of a spring ``stiffness`` around EQUILIBRIUM; spikes: index -> force."""
    rng = np.random.default_rng(seed)
    start = harness.now()
    for i in range(n):
        dx = rng.uniform(-1.0, 1.0, size=2) * spread
        force = np.asarray(stiffness) @ dx + BIAS + rng.normal(0.0, 0.02, size=2)
        harness.publish(start + 0.002 * i, EQUILIBRIUM + dx, dict(spikes).get(i, force))
        if i % 10 == 9:
            time.sleep(0.01)  # about the sensor's own rate, 1 kHz


@pytest.mark.parametrize('stiffness, words', [
    (-K_TRUE, 'not positive definite'),                     # the force sign flipped: R^2 = 1
    ([[100.0, 0.0], [0.0, -50.0]], 'not positive definite'),  # no spring at all
])
def test_an_estimate_that_is_no_spring_is_not_published(ros_context, ros_executor, capfd,
                                                        stiffness, words):
    harness = Harness(ros_context, ros_executor)
    with spinning(ros_executor):
        publish_spring(harness, stiffness)
        # Best effort (sensor-data QoS): under load a pair may be lost on the way.
        assert wait_for(lambda: harness.node.n_paired >= 190)
        count = harness.node.refused_estimates
        # Two more timer ticks on the full data, each refused: nothing was published.
        assert wait_for(lambda: harness.node.refused_estimates >= count + 2)
    assert harness.estimates == []
    assert words in capfd.readouterr().err


def test_an_ill_conditioned_estimate_is_not_published(ros_context, ros_executor, capfd):
    # y barely excited (a 12:1 spread): condition number ~12 > the limit of 5 set here.
    harness = Harness(ros_context, ros_executor, max_condition_number=5.0)
    with spinning(ros_executor):
        publish_spring(harness, K_TRUE, spread=(0.015, 0.00125))
        # Best effort (sensor-data QoS): under load a pair may be lost on the way.
        assert wait_for(lambda: harness.node.n_paired >= 190)
        count = harness.node.refused_estimates
        assert wait_for(lambda: harness.node.refused_estimates >= count + 2)
    assert harness.estimates == []
    assert 'ill-conditioned' in capfd.readouterr().err


def test_one_force_spike_does_not_move_the_default_estimate(ros_context, ros_executor):
    # One 1e6 N sample among 200 good ones gave ~1e6 N/m with plain least squares.
    harness = Harness(ros_context, ros_executor)
    with spinning(ros_executor):
        publish_spring(harness, K_TRUE, spikes={100: [1e6, 0.0]})
        assert wait_for(lambda: any(m.n_samples == 200 for m in harness.estimates))
    final = [m for m in harness.estimates if m.n_samples == 200][-1]
    estimate = np.array([[final.k11, final.k12], [final.k12, final.k22]])
    np.testing.assert_allclose(estimate, K_TRUE, atol=0.02 * 300.0)
    assert final.positive_definite
    assert harness.node.get_parameter('loss').value == 'huber'


# -- one wrongly stamped pair (issue 15, 8) ----------------------------------------------------

def test_one_pair_stamped_ahead_does_not_discard_the_data_after_it(ros_context, ros_executor):
    # A pair stamped 0.95 s ahead (inside stale_timeout) made every later good pair "out of
    # order": nothing was published again.
    harness = Harness(ros_context, ros_executor, stale_timeout=1.0)
    rng = np.random.default_rng(11)
    with spinning(ros_executor):
        start = harness.now()
        for i in range(150):
            dx = rng.uniform(-0.015, 0.015, size=2)
            stamp = start + 0.002 * i + (0.95 if i == 50 else 0.0)
            harness.publish_in_turn(stamp, EQUILIBRIUM + dx, K_TRUE @ dx + BIAS)
        assert wait_for(lambda: harness.estimates and harness.estimates[-1].n_samples == 149)
    assert harness.node.n_paired == 149
    # The odd pair is discarded as stamped in the future; nothing else is lost.
    assert harness.node.dropped == {'nan': 0, 'future': 1, 'stale': 0, 'out_of_order': 0,
                                    'unpaired': 0}
    final = harness.estimates[-1]
    estimate = np.array([[final.k11, final.k12], [final.k12, final.k22]])
    np.testing.assert_allclose(estimate, K_TRUE, atol=0.02 * 300.0)


def test_a_single_late_message_is_dropped_and_the_stream_goes_on(ros_context, ros_executor):
    harness = Harness(ros_context, ros_executor)
    with spinning(ros_executor):
        t0 = harness.now()
        send = harness.publish_in_turn
        for i in range(5):
            send(t0 + 0.01 * i, EQUILIBRIUM, [1.0, 2.0])
        send(t0 + 0.015, position=EQUILIBRIUM)                  # one late pose
        for i in range(5, 10):
            send(t0 + 0.01 * i, EQUILIBRIUM, [1.0, 2.0])
    assert harness.node.n_paired == 10
    assert harness.node.dropped['out_of_order'] == 1
    assert harness.node.dropped['future'] == 0
