"""The stiffness_shaper node in-process: the service, applying references, refusals."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import String
from vsa_interfaces.msg import CartesianStiffness, JointReferences
from vsa_interfaces.srv import ShapeStiffness

from vsa_test_support import spinning, wait_for

from vsa_ros.core.kinematics import PlanarArm
from vsa_ros.nodes.stiffness_shaper_node import LATCHED_QOS, StiffnessShaperNode

ARM = PlanarArm([0.1] * 4)


@pytest.fixture
def shaper(ros_context, ros_executor):
    """Yield (client node, service client, received messages) around a spinning shaper node."""
    node = StiffnessShaperNode(context=ros_context)
    client_node = Node('shaper_test_client', context=ros_context)
    ros_executor.add_node(node)
    ros_executor.add_node(client_node)
    received = {'references': [], 'stiffness': []}
    client_node.create_subscription(JointReferences, 'joint_references',
                                    received['references'].append, 10)
    client_node.create_subscription(CartesianStiffness, 'commanded_stiffness',
                                    received['stiffness'].append, LATCHED_QOS)
    client = client_node.create_client(ShapeStiffness, '/stiffness_shaper/shape_stiffness')
    with spinning(ros_executor):
        assert client.wait_for_service(timeout_sec=10.0)
        yield client, received
    # shutdown() forgets the nodes, so ros_executor cannot destroy them: a shaper left alive
    # keeps its latched commanded_stiffness in the graph of later tests on this domain.
    client_node.destroy_node()
    node.destroy_node()


def test_robot_description_is_latched_and_names_the_driver_shafts(ros_context, ros_executor):
    node = StiffnessShaperNode(context=ros_context, parameter_overrides=[
        Parameter('link_lengths', value=[0.1, 0.2]),
        Parameter('joint_names', value=['qbmove1', 'qbmove2']),
        Parameter('initial_positions', value=[0.5, 0.5]),
        Parameter('joint_naming', value='qbrobotics')])
    ros_executor.add_node(node)
    late = Node('rviz_like', context=ros_context)  # subscribes after the publish
    received = []
    late.create_subscription(String, 'robot_description', received.append, LATCHED_QOS)
    ros_executor.add_node(late)
    with spinning(ros_executor):
        assert wait_for(lambda: received)
    root = ET.fromstring(received[0].data)
    revolute = [j for j in root.findall('joint') if j.get('type') == 'revolute']
    assert [j.get('name') for j in revolute] == ['qbmove1_shaft_joint', 'qbmove2_shaft_joint']
    assert revolute[1].find('origin').get('xyz') == '0.1 0 0'
    assert root.find('link').get('name') == 'base_link'


GOOD_TARGET = {'target_x': 0.1125, 'target_y': 0.3198, 'target_kx': 150.0, 'target_ky': 500.0}


def assert_nothing_was_published_before_the_next(client, received):
    """
    Apply a good target and wait for it: the references before it must be none.

    One publisher, one topic: messages arrive in order, so this waits on a condition instead
    of sleeping and hoping a stray message would have arrived by then.
    """
    response = call(client, apply=True, **GOOD_TARGET)
    assert response.success and response.applied, response.message
    assert wait_for(lambda: received['references'])
    assert len(received['references']) == 1
    np.testing.assert_allclose(received['references'][0].position, response.joint_positions)


def call(client, **fields):
    request = ShapeStiffness.Request(**fields)
    future = client.call_async(request)
    assert wait_for(future.done, timeout=30.0, period=0.005), \
        'shape_stiffness did not answer within 30 s'
    return future.result()


def test_article_table2_case_is_solved_and_applied(shaper):
    client, received = shaper
    # Table 2, case T2-1 of method.md, from its q0.
    response = call(client, target_x=0.0241, target_y=0.3564, target_kx=60.0, target_ky=350.0,
                    initial_positions=[1.1472, 1.1272, -0.2472, 0.7154], apply=True)
    assert response.success, response.message
    q = np.array(response.joint_positions)
    k = np.array(response.joint_stiffnesses)
    # Check the answer independently through the kinematics (eq. 7-10).
    np.testing.assert_allclose(ARM.fk(q), [0.0241, 0.3564], atol=1e-6)
    stiffness = ARM.cartesian_stiffness(q, k)
    assert math.hypot(stiffness[0, 0] - 60.0, stiffness[1, 1] - 350.0) <= 1.7e-4
    assert response.k11 == pytest.approx(stiffness[0, 0], abs=1e-6)
    assert response.k22 == pytest.approx(stiffness[1, 1], abs=1e-6)
    assert np.all((k >= 0.5 - 1e-9) & (k <= 13.0 + 1e-9))
    assert response.applied
    assert wait_for(lambda: received['references'] and received['stiffness'])
    references = received['references'][-1]
    assert list(references.name) == ['qbmove1', 'qbmove2', 'qbmove3', 'qbmove4']
    np.testing.assert_allclose(references.position, q)
    np.testing.assert_allclose(references.stiffness, k)
    commanded = received['stiffness'][-1]
    assert commanded.source == 'commanded'
    assert commanded.k12 == pytest.approx(stiffness[0, 1], abs=1e-6)


def test_one_axis_request_may_leave_the_other_target_unset(shaper):
    client, _ = shaper
    # Table 1, case T1-1 (A = 0, B = 1): only k22 is asked for; target_kx stays at its default 0.
    response = call(client, target_x=0.0241, target_y=0.3564, target_ky=235.0, weight_x=0.0,
                    initial_positions=[1.1472, 1.1272, -0.2472, 0.7154], n_starts=1)
    assert response.success, response.message
    assert response.status == 'ok'
    stiffness = ARM.cartesian_stiffness(response.joint_positions, response.joint_stiffnesses)
    assert stiffness[1, 1] == pytest.approx(235.0, abs=2.8e-5)


def test_full_matrix_option_shapes_the_coupling(shaper):
    client, _ = shaper
    # The article's commanded experiment matrix, decoupled, at a point where it is reachable.
    response = call(client, target_x=0.1, target_y=0.25, target_kx=77.0, target_ky=308.0,
                    full_matrix=True, target_kxy=0.0)
    assert response.success, response.message
    stiffness = ARM.cartesian_stiffness(response.joint_positions, response.joint_stiffnesses)
    np.testing.assert_allclose(stiffness, [[77.0, 0.0], [0.0, 308.0]], atol=1e-3)
    assert response.k12 == pytest.approx(0.0, abs=1e-3)


def test_without_apply_nothing_is_published(shaper):
    client, received = shaper
    response = call(client, target_x=0.1125, target_y=0.3198, target_kx=150.0,
                    target_ky=500.0)
    assert response.success, response.message
    assert not response.applied
    assert_nothing_was_published_before_the_next(client, received)


@pytest.mark.parametrize('fields, words', [
    ({'target_x': math.nan, 'target_y': 0.2, 'target_kx': 100.0, 'target_ky': 100.0}, 'target'),
    ({'target_x': 0.1, 'target_y': 0.2, 'target_kx': -5.0, 'target_ky': 100.0}, 'stiffness'),
    ({'target_x': 0.1, 'target_y': 0.2, 'target_kx': 100.0, 'target_ky': 100.0,
      'initial_positions': [0.1, 0.2]}, 'initial_positions'),
    # Issue 15: the request's n_starts has the parameter's bound (1000); 2**31 - 1 with an
    # unreachable target held the node for ever.
    ({'target_x': 0.15, 'target_y': 0.2, 'target_kx': 0.01, 'target_ky': 0.01,
      'n_starts': 2147483647}, 'n_starts must be in 0..1000'),
    ({'target_x': 0.15, 'target_y': 0.2, 'target_kx': 100.0, 'target_ky': 100.0,
      'n_starts': -1}, 'n_starts must be in 0..1000'),
    ({'target_x': 0.15, 'target_y': 0.2, 'target_kx': 100.0, 'target_ky': 100.0,
      'initial_positions': [1e308, 0.5, 0.5, 0.5]}, 'within the joint limits'),
])
def test_malformed_requests_are_refused_with_a_message(shaper, fields, words):
    client, received = shaper
    response = call(client, apply=True, **fields)
    assert not response.success
    assert response.status == 'refused'
    assert words in response.message
    assert not response.applied
    assert_nothing_was_published_before_the_next(client, received)


def test_position_outside_workspace_is_reported_unreachable(shaper):
    client, received = shaper
    response = call(client, target_x=0.5, target_y=0.1, target_kx=100.0, target_ky=100.0,
                    apply=True)
    assert not response.success
    assert response.status == 'outside_workspace'
    assert 'workspace' in response.message
    assert response.n_starts == 0
    assert_nothing_was_published_before_the_next(client, received)


def test_unreachable_stiffness_returns_best_solution(shaper):
    client, _ = shaper
    # 13 N*m/rad on every joint at full reach cannot give 1e6 N/m along the arm's normal.
    response = call(client, target_x=0.0, target_y=0.35, target_kx=1e6, target_ky=1e6,
                    n_starts=3)
    assert not response.success
    assert response.status == 'stiffness_unreachable'
    assert 'stiffness' in response.message
    np.testing.assert_allclose(ARM.fk(response.joint_positions), [0.0, 0.35], atol=1e-6)


def test_bad_parameters_refuse_to_start(ros_context):
    with pytest.raises(ValueError, match='joint_names'):
        StiffnessShaperNode(context=ros_context, parameter_overrides=[
            Parameter('joint_names', value=['a', 'b'])])
    with pytest.raises(ValueError, match='initial_positions'):
        StiffnessShaperNode(context=ros_context, parameter_overrides=[
            Parameter('initial_positions', value=[1e308, 0.5, 0.5, 0.5])])


def test_a_long_search_answers_with_the_best_found_within_the_time_budget(ros_context,
                                                                          ros_executor):
    node = StiffnessShaperNode(context=ros_context, parameter_overrides=[
        Parameter('solve_time_budget', value=0.3)])
    client_node = Node('shaper_budget_client', context=ros_context)
    ros_executor.add_node(node)
    ros_executor.add_node(client_node)
    client = client_node.create_client(ShapeStiffness, '/stiffness_shaper/shape_stiffness')
    with spinning(ros_executor):
        assert client.wait_for_service(timeout_sec=10.0)
        # 0.01 N/m is softer than any configuration allows: without a budget all 1000 starts
        # run (tens of seconds).
        response = call(client, target_x=0.15, target_y=0.2, target_kx=0.01, target_ky=0.01,
                        n_starts=1000, apply=True)
        assert response.status == 'time_budget', response.message
        assert not response.success and not response.applied
        assert 'time budget of 0.3 s ran out' in response.message
        assert 1 <= response.n_starts < 1000
        assert response.solve_time < 0.3 + 0.5   # the running SLSQP stops at its next step
        np.testing.assert_allclose(ARM.fk(response.joint_positions), [0.15, 0.2], atol=1e-6)
        # The node answers the next request as usual.
        assert call(client, target_x=0.1125, target_y=0.3198, target_kx=150.0,
                    target_ky=500.0).success
