"""The planar arm's URDF (core/urdf.py): a chain that places the tip where eq. 7-9 put it."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from vsa_ros.core.urdf import planar_arm_urdf

LINKS = [0.1, 0.2, 0.15, 0.05]
JOINTS = ['qbmove1_shaft', 'qbmove2_shaft', 'qbmove3_shaft', 'qbmove4_shaft']


def tip_position(urdf, q):
    """Walk the URDF chain from the base with joint angles q; return the end effector (x, y)."""
    root = ET.fromstring(urdf)
    by_parent = {j.find('parent').get('link'): j for j in root.findall('joint')}
    link, angle, position = root.find('link').get('name'), 0.0, np.zeros(2)
    values = dict(zip(JOINTS, q))
    while link in by_parent:
        joint = by_parent[link]
        offset = float(joint.find('origin').get('xyz').split()[0])
        position = position + offset * np.array([math.cos(angle), math.sin(angle)])
        if joint.get('type') == 'revolute':
            assert joint.find('axis').get('xyz') == '0 0 1'
            angle += values[joint.get('name')]
        link = joint.find('child').get('link')
    assert link == 'end_effector'
    return position


def test_the_chain_places_the_tip_as_the_planar_kinematics():
    urdf = planar_arm_urdf(LINKS, JOINTS)
    root = ET.fromstring(urdf)
    assert [j.get('name') for j in root.findall('joint') if j.get('type') == 'revolute'] == \
        JOINTS
    assert root.find('link').get('name') == 'base_link'
    np.testing.assert_allclose(tip_position(urdf, [0, 0, 0, 0]), [0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(tip_position(urdf, [math.pi / 2, 0, 0, 0]), [0.0, 0.5],
                               atol=1e-12)
    # Elbow: 0.1 along X, then 0.2 + 0.15 + 0.05 along Y.
    np.testing.assert_allclose(tip_position(urdf, [0, math.pi / 2, 0, 0]), [0.1, 0.4],
                               atol=1e-12)


@pytest.mark.parametrize('links, joints, match', [
    ([0.1, -0.1], ['a', 'b'], 'positive'),
    ([0.1], ['a', 'b'], '2 names for 1 links'),
    ([0.1, 0.1], ['a', 'a'], 'unique'),
    ([0.1], ['a"><evil'], 'joint_names'),
])
def test_bad_arms_are_refused(links, joints, match):
    with pytest.raises(ValueError, match=match):
        planar_arm_urdf(links, joints)
