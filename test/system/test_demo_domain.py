"""vsa_demo's DDS domain: --domain-id, else the user's ROS_DOMAIN_ID, else one of its own."""

import pytest

from vsa_ros.tools import demo


def test_the_users_ros_domain_id_is_honoured():
    assert demo.demo_domain_id(None, {'ROS_DOMAIN_ID': '42'}) == 42
    assert demo.demo_domain_id(7, {'ROS_DOMAIN_ID': '42'}) == 7  # --domain-id wins
    picked = demo.demo_domain_id(None, {})
    assert picked == demo.demo_domain_id(None, {'ROS_DOMAIN_ID': ' '}) and 120 <= picked < 230


@pytest.mark.parametrize('value', ['abc', '-1', '233', '4.5'])
def test_a_bad_ros_domain_id_is_a_usage_error(value, monkeypatch, capsys, tmp_path):
    with pytest.raises(ValueError, match='ROS_DOMAIN_ID'):
        demo.demo_domain_id(None, {'ROS_DOMAIN_ID': value})
    monkeypatch.setenv('ROS_DOMAIN_ID', value)
    assert demo.main(['--quick', '--output', str(tmp_path / 'out')]) == 2
    assert 'ROS_DOMAIN_ID must be an integer' in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()  # refused before anything was made
