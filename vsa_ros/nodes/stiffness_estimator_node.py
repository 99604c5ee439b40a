"""
stiffness_estimator: Cartesian stiffness of the end effector from F/T and pose (method.md 16-21).

Subscribes (``wrench`` and ``pose`` best effort, so sensor-data and reliable publishers match)
    ``wrench`` (geometry_msgs/WrenchStamped): force applied *to* the end effector in the arm's
    base frame [N] (set ``reaction_wrench`` when the sensor reports the end effector's reaction);
    ``pose`` (geometry_msgs/PoseStamped): end-effector position [m];
    ``commanded_stiffness`` (vsa_interfaces/CartesianStiffness, reliable + transient local,
    as stiffness_shaper latches it): the reference for the orientation error and the commanded
    ellipse.
Publishes
    ``estimated_stiffness`` (vsa_interfaces/CartesianStiffness, source "estimated") with standard
    errors, residual RMS, R^2, condition number, sample count, positive definiteness and the
    orientation error to the commanded matrix [deg] (NaN until one is received).  An estimate
    that is not positive definite (not a spring: a flipped force sign, data of no spring) or
    whose condition number exceeds ``max_condition_number`` (one direction barely excited) is
    not published as the stiffness; a throttled warning says why.  The default loss is Huber
    (IRLS): one force spike among good samples would otherwise dominate a plain least-squares
    fit;
    ``estimated_stiffness_marker`` (visualization_msgs/Marker): flat CYLINDER markers, namespace
    "estimated" (id 0) and "commanded" (id 1), diameters 2 * principal stiffness *
    ``marker_scale`` [m per N/m], centred on the mean end-effector position.
Services
    ``~/reset`` (std_srvs/Trigger): forget all samples and counters.

Wrench and pose messages are paired by header stamp (nearest within ``pairing_tolerance``;
core/stamp_pairing.py).
Messages are dropped, counted in ``dropped`` and reported in a throttled warning when

- they contain NaN or inf (``nan``);
- their stamp is more than ``stale_timeout`` ahead of the node clock (``future``: a publisher
  whose clock is off, or sim time against wall stamps; not checked while the node clock reads 0,
  i.e. sim time before the first /clock message);
- their stamp is more than ``stale_timeout`` older than the newest stamp admitted on either topic
  (``stale``: old relative to the stream itself, e.g. a late burst from a reconnected publisher,
  or one topic lagging the other so far that it can never pair);
- their stamp is older than the previous message's on the same topic or than the last paired
  sample, by less than that (``out_of_order``).  Such messages are held back first: when
  three of them in a row are in order among themselves, the stamp they are behind was
  the odd one (a single pair stamped ahead of its stream), so the samples stamped after the
  first held message are discarded (counted as ``future``) and the held messages are used;
  a message in order with the stream instead ends the hold and the held ones count as
  ``out_of_order``;
- no partner arrives in time (``unpaired``).

Staleness is relative to the stream, not to the node clock, on purpose: a subscriber that lags its
publishers (a loaded machine, a stalled executor, a bag replay with its recorded stamps) receives
good samples whose stamps are seconds older than its clock, and dropping them would lose data.
For the same reason ``max_age`` counts from the newest sample's stamp. After the publishers'
clock jumps back (a restarted simulation or bag), call ``~/reset``: until then the new stamps are
older than the stream's and are dropped.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker
from vsa_interfaces.msg import CartesianStiffness

from vsa_ros.core.estimation import ellipse, OnlineStiffnessEstimator, orientation_error
from vsa_ros.core.parameter_spec import check_settings, setting
from vsa_ros.core.stamp_pairing import StampSynchroniser
from vsa_ros.core.timebase import RelativeTime
from vsa_ros.nodes.conversions import (
    ellipse_marker,
    make_cartesian_stiffness,
    pose_position_xy,
    stamp_to_nanoseconds,
    stiffness_matrix,
    wrench_force_xy,
)
from vsa_ros.nodes.parameters import declare_and_read_settings
from vsa_ros.nodes.runner import spin_node

DROP_REASONS = ('nan', 'future', 'stale', 'out_of_order', 'unpaired')
#: QoS of commanded_stiffness: stiffness_shaper latches it, so a late estimator still gets it.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: QoS of the ellipse markers: the last estimated and commanded ellipse stay for late RViz.
MARKER_QOS = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
_ESTIMATED_COLOR = (0.1, 0.4, 1.0, 0.6)
_COMMANDED_COLOR = (1.0, 0.5, 0.0, 0.4)


@dataclasses.dataclass(frozen=True)
class StiffnessEstimatorConfig:
    """The estimator's parameters (all read-only), validated together."""

    frame_id: str = setting('base_link', 'Frame of the published stiffness and markers.')
    pairing_tolerance: float = setting(
        0.002, 'Largest stamp difference of a paired wrench and pose.', unit='s',
        bounds=(0.0, 1.0))
    stale_timeout: float = setting(
        1.0, 'Drop messages whose stamp is more than this older than the newest stamp received '
             '(either topic) or ahead of the node clock.', unit='s', bounds=(1e-3, 3600.0))
    window: int = setting(
        1000, 'Newest samples kept for the estimate; 0 for no count limit.', bounds=(0, 100000))
    forgetting: float = setting(
        1.0, 'Exponential forgetting per sample, (0, 1]; 1 for none.', bounds=(0.0, 1.0))
    max_age: float = setting(
        0.0, "Drop samples older than this before the newest sample's stamp; 0 for no age "
             'limit.', unit='s', bounds=(0.0, 3600.0))
    min_samples: int = setting(
        50, 'Samples needed before an estimate is published.', bounds=(3, 100000))
    loss: str = setting(
        'huber', "Least-squares loss: 'linear' (eq. 18), or robust 'huber', 'soft_l1', "
                 "'cauchy' (outlying force samples weigh less).")
    max_condition_number: float = setting(
        100.0, 'Estimates with a larger condition number (one direction barely excited) are '
               'not published.', bounds=(1.0, 1e12))
    fit_bias: bool = setting(
        True, 'Fit a constant force offset (F/T bias and unknown equilibrium).')
    equilibrium: tuple[float, ...] = setting(
        (), 'Known equilibrium (x, y); unset or empty for unknown (fitted with the bias).',
        kind='double_array', unit='m', unset=True)
    reaction_wrench: bool = setting(
        False, "The wrench is the end effector's reaction on the sensor: negate it.")
    queue_depth: int = setting(
        1000, 'Subscription queue depth of wrench and pose.', bounds=(1, 100000))
    publish_rate: float = setting(
        5.0, 'Estimate and publish rate.', unit='Hz', bounds=(0.01, 1000.0))
    marker_scale: float = setting(
        5.0e-4, 'Ellipse drawing scale.', unit='m per N/m', bounds=(1e-9, 1.0))
    marker_thickness: float = setting(
        0.002, 'Ellipse marker height.', unit='m', bounds=(1e-6, 1.0))

    def __post_init__(self) -> None:
        check_settings(self)
        if self.forgetting <= 0.0:
            raise ValueError(f'forgetting must be in (0, 1], got {self.forgetting}')
        equilibrium = tuple(self.equilibrium)
        object.__setattr__(self, 'equilibrium', equilibrium)
        if equilibrium and (len(equilibrium) != 2
                            or not all(math.isfinite(v) for v in equilibrium)):
            raise ValueError(
                f'equilibrium must be empty or a finite (x, y) [m], got {list(equilibrium)}')
        if self.window and self.min_samples > self.window:
            raise ValueError(f'min_samples ({self.min_samples}) must be <= window '
                             f'({self.window})')


class StiffnessEstimatorNode(Node):
    """
    Estimate K_c online from paired wrench and pose messages.

    Parameters
    ----------
    **kwargs
        Passed to rclpy's Node (``context=``, ``parameter_overrides=``, ...).

    Raises
    ------
    ValueError
        On an invalid parameter value, naming the parameter.

    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('stiffness_estimator', **kwargs)
        p = declare_and_read_settings(self, StiffnessEstimatorConfig)
        try:
            self._estimator = OnlineStiffnessEstimator(
                window=p.window or None,
                forgetting=p.forgetting,
                max_age=p.max_age or None,
                equilibrium=p.equilibrium if p.equilibrium else None,
                loss=p.loss,
                fit_bias=p.fit_bias)
        except (TypeError, ValueError) as exc:
            raise ValueError(f'invalid estimator parameter (window, forgetting, max_age, '
                             f'equilibrium, loss, fit_bias): {exc}') from exc
        self.config = p
        self._force_sign = -1.0 if p.reaction_wrench else 1.0
        self._commanded: np.ndarray | None = None
        self.dropped = dict.fromkeys(DROP_REASONS, 0)
        self.received = {'wrench': 0, 'pose': 0}
        # Stamps become seconds since the first one, exactly from integer nanoseconds (epoch-
        # scale float seconds are quantised to 0.24 us; core/timebase.py). Kept across resets.
        self._time = RelativeTime()
        self.last_estimate = None
        #: Estimates not published (not positive definite or ill-conditioned).
        self.refused_estimates = 0
        self._pairing = StampSynchroniser(self._estimator, p.pairing_tolerance,
                                          p.stale_timeout, on_drop=self._drop)

        # Deep queues: a burst (a bag replay, a stalled executor) must not silently lose samples.
        # Best effort, as the sensor-data profile: F/T and mocap drivers mostly publish best
        # effort, which a reliable subscription never matches; reliable publishers match too.
        qos = QoSProfile(depth=p.queue_depth, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(WrenchStamped, 'wrench', self._on_wrench, qos)
        self.create_subscription(PoseStamped, 'pose', self._on_pose, qos)
        self.create_subscription(CartesianStiffness, 'commanded_stiffness',
                                 self._on_commanded, LATCHED_QOS)
        self._estimate_pub = self.create_publisher(CartesianStiffness, 'estimated_stiffness', 10)
        # Latched (depth 2: the estimated and the commanded ellipse), so RViz started late
        # still draws both.
        self._marker_pub = self.create_publisher(Marker, 'estimated_stiffness_marker',
                                                 MARKER_QOS)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_timer(1.0 / p.publish_rate, self._on_timer)

    # -- message handling -------------------------------------------------------------------

    def _drop(self, reason: str, topic: str, detail: str) -> None:
        self.dropped[reason] += 1
        self.get_logger().warning(
            f'dropped {topic} message ({reason}): {detail}; dropped so far {self.dropped}',
            throttle_duration_sec=2.0)

    @property
    def n_paired(self) -> int:
        """Return the number of paired samples held by the estimator."""
        return self._pairing.n_paired

    def _on_message(self, topic: str, stamp_ns: int, value: np.ndarray) -> None:
        self.received[topic] += 1
        now_ns = self.get_clock().now().nanoseconds
        # A node clock of 0 is sim time before the first /clock message: nothing to compare.
        now = self._time.seconds(now_ns) if now_ns > 0 else None
        self._pairing.offer(topic, self._time.seconds(stamp_ns), value, now)

    def _on_wrench(self, msg: WrenchStamped) -> None:
        self._on_message('wrench', stamp_to_nanoseconds(msg.header.stamp),
                         self._force_sign * wrench_force_xy(msg))

    def _on_pose(self, msg: PoseStamped) -> None:
        self._on_message('pose', stamp_to_nanoseconds(msg.header.stamp), pose_position_xy(msg))

    def _on_commanded(self, msg: CartesianStiffness) -> None:
        matrix = stiffness_matrix(msg)
        if not np.all(np.isfinite(matrix)):
            self._drop('nan', 'commanded_stiffness', 'NaN or inf value')
            return
        self._commanded = matrix

    # -- estimate ---------------------------------------------------------------------------

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        stamp = now.to_msg()
        frame = self.config.frame_id
        if self._estimator.n_samples >= self.config.min_samples:
            try:
                # max_age counts from the newest sample (now=None), not from the clock.
                estimate = self._estimator.estimate()
            except ValueError as exc:
                self.get_logger().warning(f'no estimate: {exc}', throttle_duration_sec=5.0)
                estimate = None
            problem = None if estimate is None else self._implausible(estimate)
            if problem is not None:
                self.refused_estimates += 1
                self.get_logger().warning(f'estimate not published: {problem}',
                                          throttle_duration_sec=5.0)
                estimate = None
            if estimate is not None:
                self.last_estimate = estimate
                error = math.nan
                if self._commanded is not None:
                    error = orientation_error(self._commanded, estimate.matrix)
                self._estimate_pub.publish(make_cartesian_stiffness(
                    stamp, frame, estimate.matrix, 'estimated',
                    std_errors=estimate.std_errors, residual_rms=estimate.residual_rms,
                    r_squared=estimate.r_squared, condition_number=estimate.condition_number,
                    n_samples=estimate.n_samples, orientation_error_deg=error,
                    positive_definite=estimate.positive_definite))
                self._publish_marker(stamp, 'estimated', 0, estimate.reference_position,
                                     estimate.matrix, _ESTIMATED_COLOR)
        if self._commanded is not None:
            centre = (self.last_estimate.reference_position if self.last_estimate is not None
                      else np.zeros(2))
            self._publish_marker(stamp, 'commanded', 1, centre, self._commanded,
                                 _COMMANDED_COLOR)

    def _implausible(self, estimate: Any) -> str | None:
        # Why an estimate must not be published as the stiffness (None: it may).
        k = estimate.matrix
        if not estimate.positive_definite:
            return (f'not positive definite (k11 {k[0, 0]:.4g}, k12 {k[0, 1]:.4g}, k22 '
                    f'{k[1, 1]:.4g} N/m, R^2 {estimate.r_squared:.3f}): no spring gives this; '
                    'check the wrench sign (reaction_wrench) and that the samples come from one '
                    'equilibrium')
        limit = self.config.max_condition_number
        if not estimate.condition_number <= limit:
            return (f'ill-conditioned: condition number {estimate.condition_number:.3g} > '
                    f'max_condition_number {limit:g}; perturb the end effector in both '
                    'directions')
        return None

    def _publish_marker(self, stamp: Any, namespace: str, marker_id: int, centre: np.ndarray,
                        matrix: np.ndarray, color: tuple[float, float, float, float]) -> None:
        try:
            semi_axes, angle = ellipse(matrix)
        except ValueError as exc:
            self.get_logger().warning(f'no {namespace} ellipse: {exc}',
                                      throttle_duration_sec=5.0)
            return
        self._marker_pub.publish(ellipse_marker(
            stamp, self.config.frame_id, namespace, marker_id, centre, semi_axes, angle,
            self.config.marker_scale, self.config.marker_thickness, color))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        discarded = self._estimator.n_samples
        self._estimator.reset()
        self._pairing.reset()
        self.dropped = dict.fromkeys(DROP_REASONS, 0)
        self.received = {'wrench': 0, 'pose': 0}
        self.last_estimate = None
        response.success = True
        response.message = f'discarded {discarded} samples'
        return response


def main(args: list[str] | None = None) -> None:
    """Run the stiffness_estimator node until shutdown."""
    spin_node(StiffnessEstimatorNode, args)


if __name__ == '__main__':
    main()
