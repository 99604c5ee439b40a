"""
`vsa_shape`: ask the stiffness_shaper for a target from the command line and print the answer.

For users without ros2cli. Example::

    vsa_shape 0.0241 0.3564 60 350 --q0 1.1472 1.1272 -0.2472 0.7154 --apply

Exit status: 0 when the target was reached, 1 when the shaper answered success=false, 2 when
the service could not be reached or no answer came (also when interrupted by SIGINT: one line,
no traceback).

"""

from __future__ import annotations

import argparse
import math
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from vsa_interfaces.srv import ShapeStiffness

from vsa_ros.nodes.runner import shutdown_is_quiet, sigint_ends_spin_only


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='vsa_shape', description='Call the stiffness_shaper service and print the result.')
    parser.add_argument('x', type=float, help='target end-effector x [m]')
    parser.add_argument('y', type=float, help='target end-effector y [m]')
    parser.add_argument('kx', type=float, help='target Cartesian stiffness k11 [N/m]')
    parser.add_argument('ky', type=float, help='target Cartesian stiffness k22 [N/m]')
    parser.add_argument('--kxy', type=float, default=None,
                        help='target coupling k12 [N/m]: shapes the full 2x2 matrix')
    parser.add_argument('--weights', type=float, nargs=2, default=(1.0, 1.0),
                        metavar=('A', 'B'), help='eq. 13 weights of x and y (default 1 1)')
    parser.add_argument('--q0', type=float, nargs='+', default=[],
                        help='initial joint positions [rad] (default: the last solution)')
    parser.add_argument('--starts', type=int, default=0,
                        help="local solves (default: the node's; 1 = a single local solve)")
    parser.add_argument('--apply', action='store_true',
                        help='publish the solution as joint_references')
    parser.add_argument('--service', default='/stiffness_shaper/shape_stiffness',
                        help='service name (default %(default)s)')
    parser.add_argument('--timeout', type=float, default=10.0,
                        help='seconds to wait for the service and its answer')
    return parser


def make_request(args: argparse.Namespace) -> ShapeStiffness.Request:
    request = ShapeStiffness.Request()
    request.target_x, request.target_y = args.x, args.y
    request.target_kx, request.target_ky = args.kx, args.ky
    request.full_matrix = args.kxy is not None
    request.target_kxy = args.kxy if args.kxy is not None else 0.0
    request.weight_x, request.weight_y = args.weights
    request.initial_positions = list(args.q0)
    request.n_starts = args.starts
    request.apply = args.apply
    return request


def format_response(response: ShapeStiffness.Response) -> str:
    def row(values):
        return ' '.join(f'{v:9.4f}' for v in values)

    lines = [f"{'success' if response.success else 'FAILED'}: {response.message}"]
    if len(response.joint_positions):
        lines += [
            f'joints            {" ".join(f"{n:>9}" for n in response.joint_names)}',
            f'positions [rad]   {row(response.joint_positions)}',
            f'stiffness [Nm/rad]{row(response.joint_stiffnesses)}',
            f'achieved position  x {response.achieved_x:.6f} m, y {response.achieved_y:.6f} m '
            f'(error {response.position_error:.2e} m)',
            f'achieved K_c [N/m] [[{response.k11:.3f}, {response.k12:.3f}], '
            f'[{response.k12:.3f}, {response.k22:.3f}]]',
            f'objective (eq. 13) {response.objective:.3e} N/m, {response.n_starts} start(s), '
            f'{response.solve_time * 1e3:.1f} ms' + (', applied' if response.applied else ''),
        ]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    values = (args.x, args.y, args.kx, args.ky) + (() if args.kxy is None else (args.kxy,))
    if not all(math.isfinite(v) for v in values):
        print('vsa_shape: targets must be finite numbers', file=sys.stderr)
        return 2
    # SIGINT shuts rclpy down (rclpy's handler) instead of raising KeyboardInterrupt anywhere;
    # rclpy's calls then fail on the invalid context, which means "interrupted".
    with sigint_ends_spin_only():
        rclpy.init()
        node = None
        try:
            with shutdown_is_quiet():
                node = Node('vsa_shape')
                return _call(node, args)
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    print('vsa_shape: interrupted before an answer', file=sys.stderr)
    return 2


def _call(node: Node, args: argparse.Namespace) -> int:
    client = node.create_client(ShapeStiffness, args.service)
    available = client.wait_for_service(timeout_sec=args.timeout)
    if not rclpy.ok():
        raise ExternalShutdownException()
    if not available:
        print(f'vsa_shape: service {args.service} not available after {args.timeout} s '
              '(is stiffness_shaper running?)', file=sys.stderr)
        return 2
    future = client.call_async(make_request(args))
    rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
    if not rclpy.ok():
        raise ExternalShutdownException()
    if not future.done() or future.result() is None:
        print(f'vsa_shape: no answer within {args.timeout} s', file=sys.stderr)
        return 2
    response = future.result()
    print(format_response(response))
    return 0 if response.success else 1


if __name__ == '__main__':
    sys.exit(main())
