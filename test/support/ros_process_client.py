"""A client node in the test process talking to nodes run as separate processes."""

import contextlib
import signal
import subprocess
import threading

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from vsa_test_support import spinning, wait_for


class ProcessClient:
    """A spinning client node on a private context; services called with a timeout."""

    def __init__(self, node):
        self.node = node

    def call(self, srv_type, name, request, timeout=10.0):
        """Call service ``name`` and return the response, or None if none came in time."""
        client = self.node.create_client(srv_type, name)
        try:
            assert client.wait_for_service(timeout_sec=timeout), f'no service {name}'
            future = client.call_async(request)
            wait_for(future.done, timeout=timeout)
            return future.result() if future.done() else None
        finally:
            self.node.destroy_client(client)


@contextlib.contextmanager
def process_client(domain_id, name='reliability_client'):
    """Yield a ``ProcessClient`` on DDS domain ``domain_id``; everything is torn down after."""
    context = Context()
    rclpy.init(context=context, domain_id=int(domain_id))
    executor = SingleThreadedExecutor(context=context)
    node = rclpy.create_node(name, context=context)
    executor.add_node(node)
    try:
        with spinning(executor):
            yield ProcessClient(node)
    finally:
        node.destroy_node()
        context.try_shutdown()


class NodeProcess:
    """A node executable run as a process, its output collected by a thread."""

    def __init__(self, command, env, **popen_options):
        # faulthandler dumps every thread's stack on SIGABRT: what a hung node was doing.
        env = {**env, 'PYTHONFAULTHANDLER': '1'}
        self.process = subprocess.Popen(command, env=env, stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True, **popen_options)
        self._lines = []
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.process.stdout:
            with self._lock:
                self._lines.append(line)

    @property
    def output(self):
        """Everything the process printed so far."""
        with self._lock:
            return ''.join(self._lines)

    def wait_for_output(self, text, timeout=30.0):
        """Return whether ``text`` appeared in the output before ``timeout`` [s]."""
        return bool(wait_for(lambda: text in self.output, timeout=timeout))

    def alive(self):
        """Whether the process still runs."""
        return self.process.poll() is None

    def interrupt(self, timeout=20.0, signal_number=signal.SIGINT):
        """Send SIGINT (or ``signal_number``), wait for the exit and return the exit status."""
        if self.alive():
            self.process.send_signal(signal_number)
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.send_signal(signal.SIGABRT)
            try:
                self.process.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
            self._reader.join(timeout=5.0)
            raise AssertionError(f'{self.process.args[0]} did not exit within {timeout} s of '
                                 f'signal {signal_number}; its output and thread stacks:\n'
                                 f'{self.output}') from None
        finally:
            self._reader.join(timeout=5.0)

    def kill(self):
        """Kill the process if it still runs (test clean-up)."""
        if self.alive():
            self.process.kill()
            self.process.wait(timeout=10.0)
        self._reader.join(timeout=5.0)


@contextlib.contextmanager
def node_process(command, env, **popen_options):
    """Run a node executable for the block (``popen_options`` to Popen); killed afterwards."""
    process = NodeProcess(command, env, **popen_options)
    try:
        yield process
    finally:
        process.kill()
