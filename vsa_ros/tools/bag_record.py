"""
vsa_bag_record: record ROS 2 topics into a rosbag2 bag without ros2cli.

Usage::

    vsa_bag_record -o session1 joint_states joint_references vsa_state
    vsa_bag_record -o s2 --storage mcap --duration 60 --type /cmd=sensor_msgs/msg/JointState /cmd

Each topic is recorded through a raw subscription, so the bag holds the serialized bytes exactly as
received (ros2-from-pip.md, "Bags"). A topic's type is taken from ``--type`` or from the ROS graph.
A topic is subscribed once a publisher appears, with a QoS adapted to what its publishers offer,
as ``ros2 bag record`` does: reliable only if every publisher is (a reliable subscription never
hears a best-effort publisher), transient local only if every publisher is (so a latched message
published before the recorder started is still recorded). The offered profiles are written into
the bag's ``offered_qos_profiles``, which ``vsa_bag_play`` replays.

The bag is written under a temporary name and renamed when the recording stops (Ctrl-C,
SIGTERM, ``--duration`` or ``--max-messages``), so a crash never leaves a half-written bag under
the final name.

Exit codes: 0 recorded, 1 nothing could be recorded or the bag could not be written, 2 usage.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import threading
from typing import Any, Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from vsa_ros.io.bags import BagError, BagWriter, OfferedQos, STORAGE_FORMATS
from vsa_ros.nodes.runner import sigint_ends_spin_only


def message_class(msgtype: str) -> Any:
    """
    Return the rclpy message class of a type name such as ``sensor_msgs/msg/JointState``.

    Parameters
    ----------
    msgtype : str
        ``package/msg/Type``.

    Raises
    ------
    BagError
        If the type's Python module is not installed.

    """
    parts = msgtype.split('/')
    if len(parts) != 3:
        raise BagError(f'type name must look like "package/msg/Type", got {msgtype!r}')
    try:
        module = importlib.import_module(f'{parts[0]}.{parts[1]}')
        return getattr(module, parts[2])
    except (ImportError, AttributeError) as error:
        raise BagError(f'message type {msgtype} is not installed ({error})') from None


def offered_qos(profile: QoSProfile) -> OfferedQos:
    """Return what an rclpy QoS profile offers, for a bag's ``offered_qos_profiles``."""
    # A remote endpoint's depth is not discovered (DDS does not announce it): 0, as ros2 bag
    # record stores it too.
    return OfferedQos(reliable=profile.reliability == ReliabilityPolicy.RELIABLE,
                      transient_local=profile.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                      depth=max(int(profile.depth), 0))


def qos_profile(qos: OfferedQos) -> QoSProfile:
    """Return the rclpy QoS profile of an :class:`OfferedQos`."""
    return QoSProfile(
        depth=qos.depth,
        reliability=ReliabilityPolicy.RELIABLE if qos.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local
                    else DurabilityPolicy.VOLATILE))


def absolute_topic(node: Node, topic: str) -> str:
    """Return a topic name resolved against the node's namespace (``joint_states`` -> ``/...``)."""
    if topic.startswith('/'):
        return topic
    namespace = node.get_namespace().rstrip('/')
    return f'{namespace}/{topic}'


class BagRecorder:
    """
    Record topics of a node's graph into a :class:`BagWriter` through raw subscriptions.

    Parameters
    ----------
    node : Node
        The node that subscribes (any executor may spin it).
    writer : BagWriter
        Where the messages go.
    topics : sequence of str
        Topic names (relative names are resolved against the node's namespace).
    types : dict, optional
        ``{topic: msgtype}`` for topics whose type is given rather than discovered.
    depth : int
        Subscription queue depth.
    discovery_period : float
        Seconds between looks at the graph for topics not yet subscribed.

    """

    def __init__(self, node: Node, writer: BagWriter, topics: Sequence[str],
                 types: dict[str, str] | None = None, depth: int = 1000,
                 discovery_period: float = 0.1) -> None:
        self.node = node
        self.writer = writer
        self.topics = [absolute_topic(node, t) for t in topics]
        if len(set(self.topics)) != len(self.topics):
            raise ValueError(f'topics must be unique, got {list(topics)}')
        self.types = {absolute_topic(node, t): v for t, v in (types or {}).items()}
        self.depth = depth
        #: The QoS each topic was subscribed with.
        self.qos: dict[str, QoSProfile] = {}
        self.counts = dict.fromkeys(self.topics, 0)
        self._lock = threading.Lock()
        self._subscriptions: dict[str, Any] = {}
        self._closed = False
        self.on_message: Callable[[str], None] | None = None
        self.discover()
        self._timer = node.create_timer(discovery_period, self.discover)

    @property
    def pending(self) -> list[str]:
        """Topics not subscribed yet (no publisher seen, or no type known)."""
        return [t for t in self.topics if t not in self._subscriptions]

    def discover(self) -> None:
        """Subscribe to every topic that now has a publisher and a known type."""
        if self._closed or not self.pending:
            return
        graph = dict(self.node.get_topic_names_and_types())
        for topic in self.pending:
            publishers = self.node.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # its QoS is not known before a publisher offers one
            msgtype = self.types.get(topic)
            if msgtype is None:
                found = graph.get(topic)
                if not found:
                    continue
                if len(found) > 1:
                    self.node.get_logger().warning(
                        f'{topic} has several types {found}; recording {found[0]}')
                msgtype = found[0]
            cls = message_class(msgtype)
            offered = [offered_qos(info.qos_profile) for info in publishers]
            qos = qos_profile(OfferedQos(reliable=all(q.reliable for q in offered),
                                         transient_local=all(q.transient_local
                                                             for q in offered),
                                         depth=self.depth))
            with self._lock:
                self.writer.add_topic(topic, msgtype, offered)
            self._subscriptions[topic] = self.node.create_subscription(
                cls, topic, self._callback(topic), qos, raw=True)
            self.qos[topic] = qos
            self.node.get_logger().info(
                f'recording {topic} ({msgtype}, {qos.reliability.name.lower()}, '
                f'{qos.durability.name.lower()})')

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        def store(data: bytes) -> None:
            stamp = self.node.get_clock().now().nanoseconds
            with self._lock:
                if self._closed:
                    return
                self.writer.write(topic, stamp, data)
                self.counts[topic] += 1
            if self.on_message is not None:
                self.on_message(topic)
        return store

    @property
    def total(self) -> int:
        """Messages recorded so far."""
        return sum(self.counts.values())

    def close(self) -> None:
        """Stop recording and finish the bag (renamed to its final path)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            # The bag first: after a signal the context may already be shut down, and
            # destroying entities can then fail.
            self.writer.close()
        try:
            self.node.destroy_timer(self._timer)
            for subscription in self._subscriptions.values():
                self.node.destroy_subscription(subscription)
        except Exception as error:  # rclpy raises various errors once the context is gone.
            self.node.get_logger().debug(f'cleanup after close: {error}')


def parse_type(value: str) -> tuple[str, str]:
    """Parse ``TOPIC=package/msg/Type``."""
    topic, sep, msgtype = value.partition('=')
    if not sep or not topic or msgtype.count('/') != 2:
        raise argparse.ArgumentTypeError(f'expected TOPIC=package/msg/Type, got {value!r}')
    return topic, msgtype


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    parser = argparse.ArgumentParser(
        prog='vsa_bag_record', description='Record ROS 2 topics into a rosbag2 bag (rosbags).')
    parser.add_argument('topics', nargs='+', help='topics to record')
    parser.add_argument('-o', '--output', required=True,
                        help='bag directory to create (must not exist)')
    parser.add_argument('-s', '--storage', choices=STORAGE_FORMATS, default='sqlite3',
                        help='storage format (default sqlite3)')
    parser.add_argument('--type', dest='types', action='append', type=parse_type, default=[],
                        metavar='TOPIC=TYPE', help='type of a topic instead of asking the graph')
    parser.add_argument('-d', '--duration', type=float, default=0.0,
                        help='stop after this many seconds (default: until Ctrl-C)')
    parser.add_argument('-n', '--max-messages', type=int, default=0,
                        help='stop after this many messages in all (default: no limit)')
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Record until interrupted, the duration passes or enough messages arrived."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    ros_args = []
    if '--ros-args' in args_list:
        index = args_list.index('--ros-args')
        args_list, ros_args = args_list[:index], args_list[index:]
    args = build_parser().parse_args(args_list)
    if args.duration < 0 or args.max_messages < 0:
        print('vsa_bag_record: --duration and --max-messages must be >= 0', file=sys.stderr)
        return 2
    try:
        writer = BagWriter(args.output, storage=args.storage)
    except (BagError, ValueError) as error:
        print(f'vsa_bag_record: {error}', file=sys.stderr)
        return 1
    with sigint_ends_spin_only():    # a KeyboardInterrupt inside a write would lose the bag
        return _record(args, ros_args, writer)


def _record(args: argparse.Namespace, ros_args: list[Any], writer: BagWriter) -> int:
    rclpy.init(args=['vsa_bag_record', *ros_args])
    node = rclpy.create_node('vsa_bag_record')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    recorder = None
    status = 0
    try:
        recorder = BagRecorder(node, writer, args.topics, dict(args.types))
        deadline = None
        if args.duration > 0:
            deadline = node.get_clock().now().nanoseconds + int(args.duration * 1e9)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
            if args.max_messages and recorder.total >= args.max_messages:
                break
            if deadline is not None and node.get_clock().now().nanoseconds >= deadline:
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except BagError as error:
        print(f'vsa_bag_record: {error}', file=sys.stderr)
        status = 1
    finally:
        if recorder is not None:
            recorder.close()
            pending = recorder.pending
            print(f'vsa_bag_record: wrote {args.output}: '
                  + ', '.join(f'{t} {n}' for t, n in recorder.counts.items())
                  + (f'; never saw a publisher of {pending}' if pending else ''))
            if recorder.total == 0:
                status = status or 1
        else:
            writer.abort()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    sys.exit(main())
