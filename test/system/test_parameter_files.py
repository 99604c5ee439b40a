"""
The shipped parameter files reach their node under a namespace and under a new node name.

Each executable is started as a user starts it, with a copy of its shipped file where one value is
changed, once under ``-r __ns:=/arm`` and once under ``-r __node:=<new name>``; the value is read
back through the node's own ``get_parameters`` service. A file keyed by the bare node name is
silently ignored in both cases (issue 16).
"""

from pathlib import Path
import subprocess
import time

import pytest
from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
import yaml


REPO = Path(__file__).resolve().parents[2]

# executable -> (parameter, changed value): a value no default or shipped file has.
CHANGED = {
    'qbmove_driver': ('rate', 50.0),
    'lwpr_controller': ('min_duration', 0.25),
    'stiffness_shaper': ('n_starts', 7),
    'stiffness_estimator': ('pairing_tolerance', 0.003),
    'vsa_sim': ('publish_rate', 150.0),
}
REMAPS = [('/arm', None), ('/', 'renamed')]


def changed_file(tmp_path, executable):
    """Copy the shipped file with one value changed; return its path."""
    document = yaml.safe_load((REPO / 'config' / f'{executable}.param.yaml').read_text())
    name, value = CHANGED[executable]
    (section,) = document.values()
    assert name in section['ros__parameters'] and section['ros__parameters'][name] != value
    section['ros__parameters'][name] = value
    path = tmp_path / f'{executable}.param.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


def test_every_node_reads_its_file_under_a_namespace_and_a_new_name(executable, ros_env,
                                                                    tmp_path):
    processes = {}
    try:
        for name in CHANGED:
            params = changed_file(tmp_path, name)
            for namespace, new_name in REMAPS:
                arguments = [executable(name), '--ros-args', '--params-file', str(params),
                             '-r', f'__ns:={namespace}']
                if new_name:
                    arguments += ['-r', f'__node:={name}_{new_name}']
                if name == 'vsa_sim':  # keep the simulator's pty links in this test's folder
                    arguments += ['-p', f'link_dir:={tmp_path / f"ports_{namespace[1:]}"}']
                node_path = f'{namespace.rstrip("/")}/{name}_{new_name}' if new_name else \
                    f'{namespace}/{name}'
                processes[node_path] = (name, subprocess.Popen(
                    arguments, env=ros_env, stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE, text=True))
        context = Context()
        rclpy.init(context=context, domain_id=int(ros_env['ROS_DOMAIN_ID']))
        node = rclpy.create_node('parameter_file_reader', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            for node_path, (name, process) in processes.items():
                client = node.create_client(GetParameters, f'{node_path}/get_parameters')
                deadline = time.monotonic() + 60.0
                while not client.service_is_ready() and process.poll() is None and \
                        time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=0.1)
                assert client.service_is_ready(), f'{node_path} never served get_parameters'
                parameter, value = CHANGED[name]
                future = client.call_async(GetParameters.Request(names=[parameter]))
                executor.spin_until_future_complete(future, timeout_sec=30.0)
                (got,) = future.result().values
                got_value = got.double_value if isinstance(value, float) else got.integer_value
                assert got_value == value, f'{node_path} has {parameter} {got_value}'
                node.destroy_client(client)
        finally:
            executor.shutdown()
            node.destroy_node()
            context.try_shutdown()
    finally:
        for _, process in processes.values():
            process.terminate()
        for node_path, (_, process) in processes.items():
            try:
                _, err = process.communicate(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                _, err = process.communicate()
            assert process.returncode in (0, -15), f'{node_path}: {err}'


pytestmark = pytest.mark.slow
