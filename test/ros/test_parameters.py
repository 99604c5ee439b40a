"""nodes/parameters.py: ROS parameters declared from a settings dataclass and read back into it."""

import dataclasses

import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from vsa_ros.core.parameter_spec import check_settings, setting
from vsa_ros.nodes.parameters import declare_and_read_settings, declare_settings, read_settings


@dataclasses.dataclass(frozen=True)
class Example:
    port: str = setting(description='Port.', kind='string', required='give a port, e.g. p:=x')
    rate: float = setting(100.0, 'Cycle rate.', unit='Hz', bounds=(0.1, 2000.0))
    retries: int = setting(2, 'Extra attempts.', bounds=(0, 10))
    tolerance: float = setting(1e-6, 'Accepted error.', unit='m', read_only=False)
    ids: tuple[int, ...] = setting((1, 2), 'Board IDs.')
    names: tuple[str, ...] = setting((), 'Names; unset: none.', kind='string_array',
                                     unset=True)
    derived: int = 0

    def __post_init__(self):
        check_settings(self)
        if len(self.ids) != 2:
            raise ValueError(f'ids must be 2 IDs, got {list(self.ids)}')


def make_node(ros_context, **overrides):
    return Node('parameters_test', context=ros_context, parameter_overrides=[
        Parameter(name, value=value) for name, value in overrides.items()])


def test_descriptors_come_from_the_settings(ros_context):
    node = make_node(ros_context)
    try:
        declare_settings(node, Example)
        rate = node.describe_parameter('rate')
        assert rate.description == 'Cycle rate [Hz].' and rate.read_only
        assert rate.type == ParameterType.PARAMETER_DOUBLE
        assert [(r.from_value, r.to_value, r.step) for r in rate.floating_point_range] == \
            [(0.1, 2000.0, 0.0)]
        retries = node.describe_parameter('retries')
        assert [(r.from_value, r.to_value, r.step) for r in retries.integer_range] == \
            [(0, 10, 1)]
        assert not node.describe_parameter('tolerance').read_only
        assert node.describe_parameter('ids').type == ParameterType.PARAMETER_INTEGER_ARRAY
        # Required and unset settings are typed parameters without a value.
        assert node.describe_parameter('port').type == ParameterType.PARAMETER_STRING
        assert node.describe_parameter('names').type == ParameterType.PARAMETER_STRING_ARRAY
        assert node.get_parameter('ids').value == [1, 2]
        assert not node.has_parameter('derived')
    finally:
        node.destroy_node()


def test_values_read_back_into_the_dataclass(ros_context):
    node = make_node(ros_context, port='/dev/ttyUSB0', rate=50.0, names=['a', 'b'])
    try:
        config = declare_and_read_settings(node, Example, derived=7)
        assert config == Example(port='/dev/ttyUSB0', rate=50.0, names=('a', 'b'), derived=7)
        assert isinstance(config.ids, tuple)
    finally:
        node.destroy_node()


def test_a_required_setting_is_refused_naming_it(ros_context):
    node = make_node(ros_context)
    try:
        declare_settings(node, Example)
        with pytest.raises(ValueError, match="parameter 'port' is required: give a port"):
            read_settings(node, Example)
    finally:
        node.destroy_node()


def test_the_dataclass_refusal_reaches_the_caller(ros_context):
    node = make_node(ros_context, port='p', ids=[1, 2, 3])
    try:
        with pytest.raises(ValueError, match=r'ids must be 2 IDs, got \[1, 2, 3\]'):
            declare_and_read_settings(node, Example)
    finally:
        node.destroy_node()


@pytest.mark.parametrize('overrides, error', [
    ({'rate': 5000.0}, InvalidParameterValueException),
    ({'rate': 100}, InvalidParameterTypeException),
    ({'retries': -1}, InvalidParameterValueException),
])
def test_overrides_of_the_wrong_type_or_range_are_refused_at_declaration(ros_context,
                                                                         overrides, error):
    node = make_node(ros_context, port='p', **overrides)
    try:
        with pytest.raises(error):
            declare_settings(node, Example)
    finally:
        node.destroy_node()


def test_read_only_settings_refuse_changes_and_writable_ones_take_them_within_range(
        ros_context):
    node = make_node(ros_context, port='p')
    try:
        declare_settings(node, Example)
        assert not node.set_parameters([Parameter('rate', value=50.0)])[0].successful
        assert node.get_parameter('rate').value == 100.0
        assert node.set_parameters([Parameter('tolerance', value=1e-3)])[0].successful
        assert node.get_parameter('tolerance').value == 1e-3
    finally:
        node.destroy_node()
