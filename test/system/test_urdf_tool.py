"""vsa_urdf: the arm's URDF from the shaper's parameter file, as the launch files use it."""

import xml.etree.ElementTree as ET

from vsa_ros.tools import urdf


def revolute(text):
    return [j for j in ET.fromstring(text).findall('joint') if j.get('type') == 'revolute']


def test_the_shipped_file_gives_the_four_link_arm_with_the_driver_shaft_names(capsys):
    assert urdf.main([]) == 0
    joints = revolute(capsys.readouterr().out)
    assert [j.get('name') for j in joints] == [f'qbmove{i}_shaft' for i in range(1, 5)]
    assert [j.find('origin').get('xyz') for j in joints] == [
        '0.0 0 0', '0.1 0 0', '0.1 0 0', '0.1 0 0']


def test_names_and_naming_can_be_overridden_and_a_bad_file_is_refused(tmp_path, capsys):
    assert urdf.main(['--joint-names', 'a', 'b', 'c', 'd', '--joint-naming', 'qbrobotics']) == 0
    assert [j.get('name') for j in revolute(capsys.readouterr().out)] == [
        'a_shaft_joint', 'b_shaft_joint', 'c_shaft_joint', 'd_shaft_joint']
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    link_lengths: [0.1, -0.2]\n'
                   '    joint_names: [a, b]\n')
    assert urdf.main(['--params-file', str(bad)]) == 2
    assert 'link_lengths must be positive' in capsys.readouterr().err
