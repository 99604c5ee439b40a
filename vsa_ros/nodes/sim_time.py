"""
Refuse ``use_sim_time`` changes of a running node.

rclpy switches a node's clock to ``/clock`` the moment ``use_sim_time`` is set.  In the driver
that made every bus cycle's stamp arithmetic fail (ROS time 0 minus the reading's age) and
joint_states and /diagnostics stopped while the motors stayed powered; the controller's timers
(command re-send, saves) stopped with the clock.  A node of hardware keeps the clock it started
with: give ``use_sim_time`` at start (``--ros-args -p use_sim_time:=true``) or not at all.
"""

from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

__all__ = ['refuse_sim_time_changes']


def refuse_sim_time_changes(node: Node) -> None:
    """
    Make ``node`` refuse any change of ``use_sim_time`` after this call.

    The check runs before rclpy's own time-source callback (rclpy puts later callbacks first),
    so a refused change leaves the clock as it was.

    Parameters
    ----------
    node : rclpy.node.Node
        The node; its current ``use_sim_time`` value is kept.

    """
    started_with = bool(node.get_parameter('use_sim_time').value)

    def check(parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'use_sim_time' and parameter.value != started_with:
                reason = (f'use_sim_time cannot change while {node.get_name()} runs (it is '
                          f'{str(started_with).lower()}); restart the node with it set')
                node.get_logger().warning(f'refused: {reason}')
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
