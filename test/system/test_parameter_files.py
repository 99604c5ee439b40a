"""
The shipped parameter files reach their node under a namespace and under a new node name.

Each executable is started as a user starts it, with a copy of its shipped file where one value is
changed, once under ``-r __ns:=/arm`` and once under ``-r __node:=<name>_2`` (the name of the
hardware launch's second driver); the value is read back through the node's own
``get_parameters`` service. A file keyed by the bare node name is silently ignored in both cases
(issue 16).
"""

import contextlib
from pathlib import Path
import signal

import pytest
from rcl_interfaces.srv import GetParameters
from ros_process_client import node_process, process_client
from vsa_test_support import wait_for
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
# (namespace, node name suffix): qbmove_driver_2 is vsa_hardware.launch.py's second driver.
REMAPS = [('/arm', None), ('/', '2')]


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


def read_parameter(client, node_path, process, parameter):
    """Return ``parameter`` of the node at ``node_path`` (a ParameterValue) via its service."""
    service = client.node.create_client(GetParameters, f'{node_path}/get_parameters')
    try:
        assert wait_for(lambda: service.service_is_ready() or not process.alive(), timeout=60.0)
        assert service.service_is_ready(), \
            f'{node_path} never served get_parameters:\n{process.output}'
        # A request sent just as the service is discovered can lose its reply under load (the
        # reply writer not yet matched): ask again rather than wait for it.
        for _ in range(3):
            future = service.call_async(GetParameters.Request(names=[parameter]))
            if wait_for(future.done, timeout=10.0):
                (value,) = future.result().values
                return value
        raise AssertionError(f'{node_path} did not answer get_parameters:\n{process.output}')
    finally:
        client.node.destroy_client(service)


def test_every_node_reads_its_file_under_a_namespace_and_a_new_name(executable, ros_env,
                                                                    tmp_path):
    with contextlib.ExitStack() as stack:
        processes = {}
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
                processes[node_path] = (name, stack.enter_context(
                    node_process(arguments, ros_env)))
        client = stack.enter_context(
            process_client(ros_env['ROS_DOMAIN_ID'], 'parameter_file_reader'))
        for node_path, (name, process) in processes.items():
            parameter, value = CHANGED[name]
            got = read_parameter(client, node_path, process, parameter)
            got_value = got.double_value if isinstance(value, float) else got.integer_value
            assert got_value == value, f'{node_path} has {parameter} {got_value}'
        for node_path, (_, process) in processes.items():
            # A node that does not exit gets SIGABRT: the failure shows every thread's stack.
            status = process.interrupt(signal_number=signal.SIGTERM)
            assert status in (0, -signal.SIGTERM), f'{node_path} exit {status}:\n{process.output}'


pytestmark = pytest.mark.slow
