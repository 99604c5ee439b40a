"""
vsa_bag_play: publish a rosbag2 bag's messages at their recorded timing, without ros2cli.

Usage::

    vsa_bag_play session1                 # as recorded
    vsa_bag_play session1 --rate 4 --topics /joint_states
    vsa_bag_play session1 --loop --clock --start-offset 30   # /clock for use_sim_time nodes

The stored serialized bytes are published unchanged (``Publisher.publish(bytes)``), each at
``start + (t - t_first) / rate`` on the monotonic clock, where t are the bag's receive stamps.
Before the first message the player waits ``--delay`` seconds so subscribers can discover it.
Each topic is published with the QoS its publishers offered when it was recorded
(``offered_qos_profiles``): a latched topic stays latched, a best-effort one stays best effort.
Topics whose message type is not installed (``/tf_static`` without tf2_msgs) are skipped with one
warning, as ``ros2 bag play`` does.

``--start-offset`` skips the bag's first seconds; ``--loop`` plays it again until interrupted;
``--clock`` publishes the bag's time on ``/clock`` (rosgraph_msgs/Clock, at the given rate and
before every message), so nodes with ``use_sim_time`` follow the recording's clock.

Exit codes: 0 played (or stopped by SIGINT), 1 the bag could not be read, 2 usage.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from typing import Any, Callable, Sequence

from builtin_interfaces.msg import Time
import rclpy
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from vsa_ros.io.bags import bag_offered_qos, bag_topics, BagError, read_bag, replay_qos
from vsa_ros.nodes.runner import shutdown_is_quiet, sigint_ends_spin_only
from vsa_ros.tools.bag_record import message_class, qos_profile


class BagPlayer:
    """
    Publish a bag's messages on a node at the recorded timing.

    Parameters
    ----------
    node : Node
        The node that publishes.
    path : str
        Bag directory.
    rate : float
        Speed factor (> 0): 2 plays twice as fast.
    topics : sequence of str, optional
        Only these topics (all if None).
    depth : int
        Publisher queue depth.
    start_offset : float
        Skip messages earlier than this many seconds after the bag's first one [s], >= 0.
    loop : bool
        Play again from the start (offset) until stopped.
    clock_rate : float
        Publish the bag's time on ``/clock`` at this rate [Hz]; 0 for no clock.

    """

    def __init__(self, node: Node, path: str, rate: float = 1.0,
                 topics: Sequence[str] | None = None, depth: int = 1000,
                 start_offset: float = 0.0, loop: bool = False,
                 clock_rate: float = 0.0) -> None:
        if not rate > 0.0:
            raise ValueError(f'rate must be > 0, got {rate!r}')
        if not (math.isfinite(start_offset) and start_offset >= 0.0):
            raise ValueError(f'start_offset must be >= 0 s, got {start_offset!r}')
        if not (math.isfinite(clock_rate) and clock_rate >= 0.0):
            raise ValueError(f'clock_rate must be >= 0 Hz, got {clock_rate!r}')
        self.start_offset_ns = int(round(start_offset * 1e9))
        self.loop = bool(loop)
        self.clock_period = 1.0 / clock_rate if clock_rate > 0.0 else 0.0
        self.clock_publisher = (node.create_publisher(Clock, '/clock', 10)
                                if clock_rate > 0.0 else None)
        self.node = node
        self.path = path
        self.rate = float(rate)
        available = bag_topics(path)
        if topics is not None:
            missing = [t for t in topics if t not in available]
            if missing:
                raise BagError(f'bag {path} has no topic {missing}; it has {sorted(available)}')
            available = {t: available[t] for t in topics}
        offered = bag_offered_qos(path)
        self.publishers = {}
        #: Topics left out because their type is not installed: {topic: msgtype}.
        self.skipped: dict[str, str] = {}
        for topic, (msgtype, _) in available.items():
            try:
                cls = message_class(msgtype)
            except BagError:
                self.skipped[topic] = msgtype
                continue
            qos = qos_profile(replay_qos(offered.get(topic, []), depth))
            self.publishers[topic] = node.create_publisher(cls, topic, qos)
        if self.skipped:
            node.get_logger().warning(
                'not playing topics of types not installed here: '
                + ', '.join(f'{t} ({m})' for t, m in sorted(self.skipped.items())))
        self.topics = {t: v for t, v in available.items() if t in self.publishers}
        self.published = 0
        #: Time of each publish after the first [s] on the player's clock.
        self.publish_times: list[float] = []

    def play(self, stop: threading.Event | None = None,
             clock: Callable[[], float] = time.monotonic,
             sleep: Callable[[float], None] = time.sleep) -> int:
        """
        Publish every message at its time (again and again with ``loop``); return the count.

        Parameters
        ----------
        stop : threading.Event, optional
            Set it to stop early.
        clock, sleep : callable
            Monotonic clock [s] and sleep function.

        """
        while True:
            published = self.published
            if not self._play_once(stop, clock, sleep) or not self.loop or \
                    self.published == published:
                return self.published

    def _stopped(self, stop: threading.Event | None) -> bool:
        # Asked to stop, or Ctrl-C shut the context down.
        return (stop is not None and stop.is_set()) or not self.node.context.ok()

    def _publish_clock(self, bag_ns: int) -> None:
        if self.clock_publisher is not None:
            self.clock_publisher.publish(Clock(clock=Time(sec=bag_ns // 1_000_000_000,
                                                          nanosec=bag_ns % 1_000_000_000)))

    def _play_once(self, stop: threading.Event | None, clock: Callable[[], float],
                   sleep: Callable[[float], None]) -> bool:
        # One pass over the bag; False if stopped. Times are integer ns of the bag's clock.
        start = None
        first = None
        for message in read_bag(self.path, list(self.topics)):
            if self._stopped(stop):
                return False
            if first is None:
                first = message.timestamp + self.start_offset_ns
            if message.timestamp < first:
                continue
            if start is None:
                start = clock()
                self._publish_clock(first)
            due = start + (message.timestamp - first) * 1e-9 / self.rate
            while True:
                remaining = due - clock()
                if remaining <= 0.0:
                    break
                step = min(remaining, self.clock_period or 0.1)
                if stop is not None:
                    if stop.wait(step):
                        return False
                else:
                    sleep(step)
                if self._stopped(stop):
                    return False    # a SIGINT shut the context down while it waited
                if self.clock_period:
                    self._publish_clock(first + int((clock() - start) * self.rate * 1e9))
            if self._stopped(stop):
                return False
            self._publish_clock(message.timestamp)
            self.publishers[message.topic].publish(message.data)
            self.publish_times.append(clock() - start)
            self.published += 1
        return True


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    parser = argparse.ArgumentParser(
        prog='vsa_bag_play', description='Publish a rosbag2 bag at its recorded timing.')
    parser.add_argument('bag', help='bag directory')
    parser.add_argument('-r', '--rate', type=float, default=1.0,
                        help='speed factor, > 0 (default 1: as recorded)')
    parser.add_argument('--topics', nargs='+', default=None, help='only these topics')
    parser.add_argument('--delay', type=float, default=1.0,
                        help='seconds to wait before the first message, for discovery')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='SECONDS',
                        help="start this many seconds after the bag's first message")
    parser.add_argument('-l', '--loop', action='store_true',
                        help='play again from the start until interrupted')
    parser.add_argument('--clock', type=float, nargs='?', const=40.0, default=0.0,
                        metavar='HZ', help='publish the bag time on /clock (default 40 Hz)')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Play a bag (once, or until interrupted with --loop)."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    ros_args: list[Any] = []
    if '--ros-args' in args_list:
        index = args_list.index('--ros-args')
        args_list, ros_args = args_list[:index], args_list[index:]
    args = build_parser().parse_args(args_list)
    if not args.rate > 0.0 or args.delay < 0.0 or args.start_offset < 0.0 or args.clock < 0.0:
        print('vsa_bag_play: --rate must be > 0, --delay, --start-offset and --clock >= 0',
              file=sys.stderr)
        return 2
    # SIGINT shuts rclpy down instead of raising KeyboardInterrupt anywhere (as vsa_bag_record);
    # the player stops when it sees that.
    with sigint_ends_spin_only():
        return _play(args, ros_args)


def _play(args: argparse.Namespace, ros_args: list[Any]) -> int:
    rclpy.init(args=['vsa_bag_play', *ros_args])
    node = None
    status = 0
    try:
        with shutdown_is_quiet():   # a publish racing with the shutdown is the shutdown
            node = rclpy.create_node('vsa_bag_play')
            player = BagPlayer(node, args.bag, rate=args.rate, topics=args.topics,
                               start_offset=args.start_offset, loop=args.loop,
                               clock_rate=args.clock)
            end_of_delay = time.monotonic() + args.delay
            while rclpy.ok() and time.monotonic() < end_of_delay:   # SIGINT ends the delay
                time.sleep(min(0.05, max(0.0, end_of_delay - time.monotonic())))
            count = player.play()
            print(f'vsa_bag_play: published {count} messages from {args.bag}')
    except BagError as error:
        print(f'vsa_bag_play: {error}', file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
