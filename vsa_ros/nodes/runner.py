"""
The one `main()` of every vsa_ros node: the Jazzy spin pattern plus clear start-up errors.

Jazzy's pattern (style.md, ros2/demos): ``rclpy.init(args=args)``, spin, ``KeyboardInterrupt`` and
``ExternalShutdownException`` end it quietly, the node is destroyed and ``rclpy.try_shutdown()``
runs in ``finally``. A node whose parameters are refused raises ValueError in its constructor;
that is reported as one line on stderr and exit status 1, not as a traceback.

SIGINT can arrive at any moment, and rclpy's handler shuts the context down from another thread
before (or without) Python raising KeyboardInterrupt.  Two races made a clean SIGINT exit 1 with a
traceback: rclpy.spin creating its executor after the context was shut down ("failed to create
guard_condition: context is not valid", then ``'SingleThreadedExecutor' object has no attribute
'_sigint_gc'`` from its ``__del__``), and a callback publishing just after the shutdown
("publisher's context is invalid").  So the executor is made right after ``rclpy.init``, before
anything can take time, and an error raised once the context is shut down counts as shutdown.

rclpy's handler also chains to Python's, which raises KeyboardInterrupt at whatever bytecode the
main thread runs, even between a lock's ``__enter__`` and the registration of its exit (in
``contextlib.ExitStack``): the lock then stays held, and vsa_sim hung for ever in its bus's
``stop`` (seen twice in 90 CI runs).  So while rclpy's handler is installed, the first SIGINT
does not raise: the shut-down context alone ends the spin, at a callback boundary.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
import contextlib
import signal
import sys
from types import FrameType

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import get_current_signal_handlers_options, SignalHandlerOptions


#: Longest wait [s] of the spin loop before it checks whether the context was shut down.
SHUTDOWN_POLL = 0.1


@contextlib.contextmanager
def sigint_ends_spin_only() -> Iterator[None]:
    """
    Within: a SIGINT shuts rclpy down (its own handler) without raising KeyboardInterrupt.

    Enter before ``rclpy.init``.  A SIGINT while rclpy's handler is not installed (before init,
    after shutdown) or a second one (the user insists) raises KeyboardInterrupt as usual.
    """
    received = 0

    def on_sigint(signum: int, frame: FrameType | None) -> None:
        nonlocal received
        received += 1
        if received > 1 or get_current_signal_handlers_options() not in (
                SignalHandlerOptions.SIGINT, SignalHandlerOptions.ALL):
            raise KeyboardInterrupt
    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def shutdown_is_quiet() -> Iterator[None]:
    """
    Within: an exception raised because SIGINT shut rclpy down ends the block quietly.

    That is KeyboardInterrupt, ExternalShutdownException, or any error while ``rclpy.ok()`` is
    false (a call racing with the shutdown fails on the invalid context); anything else
    propagates. For command-line tools under `sigint_ends_spin_only`.
    """
    try:
        yield
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: B902 - what rclpy raises once SIGINT shut its context down
        if rclpy.ok():
            raise


def spin_node(make_node: Callable[[], Node], args: list[str] | None = None, *,
              on_start: Callable[[Node], None] | None = None) -> None:
    """
    Create a node, spin it until shutdown, and clean up.

    Parameters
    ----------
    make_node : callable
        Returns the node; called after ``rclpy.init``.
    args : list of str, optional
        Command-line arguments for ``rclpy.init`` (``--ros-args ...``).
    on_start : callable, optional
        Called with the node before spinning (e.g. lifecycle autostart).

    """
    with sigint_ends_spin_only():
        _spin(make_node, args, on_start)


def _spin(make_node: Callable[[], Node], args: list[str] | None,
          on_start: Callable[[Node], None] | None) -> None:
    rclpy.init(args=args)
    node = None
    executor = None
    try:
        # A SingleThreadedExecutor (see qbmove_driver_node.main for why not more), made first:
        # from here on a SIGINT at any point ends spin() cleanly.
        executor = SingleThreadedExecutor()
        node = make_node()
        executor.add_node(node)
        if on_start is not None:
            on_start(node)
        # Not executor.spin(): rclpy's signal thread can wake the wait (its guard condition)
        # before it shuts the context down, and a node with no timer then waits for ever
        # (stiffness_shaper, 1 SIGINT in 12). The bounded wait re-checks the context.
        while rclpy.ok():
            executor.spin_once(timeout_sec=SHUTDOWN_POLL)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as error:
        if not rclpy.ok():
            pass   # raised by the shutdown racing with a callback, not by a parameter
        elif node is not None:  # an error while running, not a refused parameter: keep it loud
            raise
        else:
            print(f'error: {error}', file=sys.stderr)
            raise SystemExit(1)
    except Exception:  # noqa: B902 - anything else is loud, unless it raced with shutdown
        if rclpy.ok():
            raise
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
