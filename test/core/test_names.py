"""Joint names are plain identifiers wherever they become file names (issue 15, 9)."""

import pytest

from vsa_ros.core.names import check_identifier


@pytest.mark.parametrize('name', ['qbmove1', 'j', '_x', 'Left_Arm_2'])
def test_identifiers_are_accepted(name):
    assert check_identifier(name, 'joint_names entries') == name


@pytest.mark.parametrize('name', ['', '../../x', 'a/b', '..', '1abc', 'a.b', 'a b', 'a\n',
                                  'é', None, 3])
def test_anything_else_is_refused_naming_the_parameter(name):
    with pytest.raises(ValueError, match='joint_names entries must be identifiers'):
        check_identifier(name, 'joint_names entries')
