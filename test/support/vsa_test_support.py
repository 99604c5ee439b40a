"""Helpers shared by the tests: polling for a condition, spinning an executor in a thread."""

import contextlib
import os
import threading
import time


def wait_for(condition, timeout=10.0, period=0.01):
    """
    Poll ``condition`` until it is truthy or ``timeout`` [s] passes; return its last value.

    Real time on a loaded 2-core machine: tests wait for what they expect instead of sleeping
    for a fixed time.

    """
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value or time.monotonic() > deadline:
            return value
        time.sleep(period)


@contextlib.contextmanager
def spinning(executor):
    """
    Spin the executor in a thread; stop and join the thread, then shut the executor down.

    The thread is stopped before ``shutdown``: rclpy's shutdown destroys the executor's guard
    condition, and a spin() still building its wait set then died with an AttributeError
    (PytestUnhandledThreadExceptionWarning).
    """
    stop = threading.Event()

    def spin():
        while not stop.is_set() and executor.context.ok():
            executor.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=spin, name='spin', daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=5.0)
        executor.shutdown(timeout_sec=2.0)
        assert not thread.is_alive()


def prepend_to_pythonpath(path):
    """Return PYTHONPATH with ``path`` first; apt ROS keeps /opt/ros/... there, so keep it."""
    return os.pathsep.join(filter(None, [str(path), os.environ.get('PYTHONPATH')]))
