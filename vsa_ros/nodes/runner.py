"""
The one `main()` of every vsa_ros node: the Jazzy spin pattern plus clear start-up errors.

Jazzy's pattern (style.md, ros2/demos): ``rclpy.init(args=args)``, spin, ``KeyboardInterrupt`` and
``ExternalShutdownException`` end it quietly, the node is destroyed and ``rclpy.try_shutdown()``
runs in ``finally``. A node whose parameters are refused raises ValueError in its constructor;
that is reported as one line on stderr and exit status 1, not as a traceback.
"""

from __future__ import annotations

from collections.abc import Callable
import sys

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node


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
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        if on_start is not None:
            on_start(node)
        # rclpy.spin: a SingleThreadedExecutor (see qbmove_driver_node.main for why not more).
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as error:
        if node is not None:  # an error while running, not a refused parameter: keep it loud
            raise
        print(f'error: {error}', file=sys.stderr)
        raise SystemExit(1)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
