"""The demo's own ROS client node (service calls, data collection), spun in a thread."""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Callable, Sequence

import numpy as np

from vsa_ros.tools.demo.processes import ProcessSupervisor
from vsa_ros.tools.demo.settings import DemoError


class Latest:
    """The newest message of a topic with its arrival time, waitable."""

    def __init__(self) -> None:
        self._condition = threading.Condition()
        self.message: Any = None
        self.received: float = -math.inf
        self.count = 0

    def put(self, message: Any) -> None:
        with self._condition:
            self.message = message
            self.received = time.monotonic()
            self.count += 1
            self._condition.notify_all()

    def wait(self, predicate: Callable[[Any], bool] | None = None, timeout: float = 10.0,
             after: float = -math.inf) -> Any:
        """Return the newest message received after `after` that satisfies `predicate`."""
        deadline = time.monotonic() + timeout
        with self._condition:
            while True:
                message = self.message
                if (message is not None and self.received > after
                        and (predicate is None or predicate(message))):
                    return message
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    return None
                self._condition.wait(min(remaining, 0.1))


class Recorder:
    """Rows converted from a topic's messages while recording is on."""

    def __init__(self, convert: Callable[[Any], Sequence[float]]) -> None:
        self._convert = convert
        self._lock = threading.Lock()
        self._rows: list[Sequence[float]] = []
        self.recording = False

    def put(self, message: Any) -> None:
        if not self.recording:
            return
        row = self._convert(message)
        with self._lock:
            self._rows.append(row)

    def start(self) -> None:
        with self._lock:
            self._rows = []
        self.recording = True

    def stop(self) -> np.ndarray:
        self.recording = False
        with self._lock:
            return np.asarray(self._rows, dtype=float)


class DemoClient:
    """
    The demo's ROS node in a private context, spun by an executor in a thread.

    `close` shuts the executor down, joins the thread, destroys the node and then the context
    (exiting while a spin thread runs would abort and leave shared memory behind).

    Parameters
    ----------
    domain_id : int
        DDS domain of the demo's processes.

    """

    def __init__(self, domain_id: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = Context()
        # No rclpy signal handlers: Ctrl-C stays a KeyboardInterrupt, so main's cleanup runs.
        rclpy.init(context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('vsa_demo', context=self.context)
        # Its callbacks only record messages; rclpy 7.1's MultiThreadedExecutor would busy-loop
        # (ros2/rclpy#1452) and take CPU from the processes the demo measures.
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name='vsa_demo_spin', daemon=True)
        self._thread.start()
        self._clients: dict[str, Any] = {}

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException, ShutdownException
        try:
            self.executor.spin()
        except (ExternalShutdownException, ShutdownException):
            pass

    def close(self) -> None:
        """Stop spinning, join the thread, destroy the node and shut the context down."""
        try:
            self.executor.shutdown(timeout_sec=5.0)
        finally:
            self._thread.join(timeout=10.0)
            for client in self._clients.values():
                self.node.destroy_client(client)
            self.node.destroy_node()
            self.context.try_shutdown()

    def subscribe(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                  latched: bool = False, depth: int = 200) -> None:
        """Subscribe `callback` to `topic` (transient-local for latched topics)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        qos = QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                         durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                     else DurabilityPolicy.VOLATILE))
        self.node.create_subscription(msg_type, topic, callback, qos)

    def publisher(self, msg_type: Any, topic: str, depth: int = 10) -> Any:
        return self.node.create_publisher(msg_type, topic, depth)

    def wait_for_service(self, srv_type: Any, name: str, timeout: float, step: str,
                         supervisor: ProcessSupervisor | None = None) -> None:
        """Wait until `name` has a server, or raise DemoError naming the missing service."""
        client = self._client(srv_type, name)
        deadline = time.monotonic() + timeout
        while not client.wait_for_service(timeout_sec=0.2):
            if supervisor is not None:
                supervisor.check_alive(step)
            if time.monotonic() > deadline:
                raise DemoError(step, f'service {name} not available after {timeout:.0f} s')

    def call(self, srv_type: Any, name: str, request: Any, timeout: float, step: str) -> Any:
        """Call a service and return its response, or raise DemoError on a timeout."""
        client = self._client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise DemoError(step, f'service {name} not available after {timeout:.0f} s')
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            raise DemoError(step, f'service {name} did not answer within {timeout:.0f} s')
        if future.exception() is not None:
            raise DemoError(step, f'service {name} failed: {future.exception()!r}')
        return future.result()

    def _client(self, srv_type: Any, name: str) -> Any:
        if name not in self._clients:
            self._clients[name] = self.node.create_client(srv_type, name)
        return self._clients[name]

    def wait_for_message(self, latest: Latest, topic: str, timeout: float, step: str,
                         supervisor: ProcessSupervisor | None = None,
                         predicate: Callable[[Any], bool] | None = None,
                         after: float = -math.inf) -> Any:
        """Wait for a message on `topic` (as collected in `latest`), or raise DemoError."""
        deadline = time.monotonic() + timeout
        while True:
            message = latest.wait(predicate, timeout=min(0.5, timeout), after=after)
            if message is not None:
                return message
            if supervisor is not None:
                supervisor.check_alive(step)
            if time.monotonic() > deadline:
                what = 'no message' if latest.count == 0 else 'no suitable message'
                raise DemoError(step, f'{what} on topic {topic} within {timeout:.0f} s '
                                f'({latest.count} received)')
