"""vsa_demo's environment: its DDS domain, and its config and executables on apt ROS."""

import pytest

from vsa_ros.tools.demo import cli, settings


def test_the_users_ros_domain_id_is_honoured():
    assert cli.demo_domain_id(None, {'ROS_DOMAIN_ID': '42'}) == 42
    assert cli.demo_domain_id(7, {'ROS_DOMAIN_ID': '42'}) == 7  # --domain-id wins
    picked = cli.demo_domain_id(None, {})
    assert picked == cli.demo_domain_id(None, {'ROS_DOMAIN_ID': ' '}) and 120 <= picked < 230


@pytest.mark.parametrize('value', ['abc', '-1', '233', '4.5'])
def test_a_bad_ros_domain_id_is_a_usage_error(value, monkeypatch, capsys, tmp_path):
    with pytest.raises(ValueError, match='ROS_DOMAIN_ID'):
        cli.demo_domain_id(None, {'ROS_DOMAIN_ID': value})
    monkeypatch.setenv('ROS_DOMAIN_ID', value)
    assert cli.main(['--quick', '--output', str(tmp_path / 'out')]) == 2
    assert 'ROS_DOMAIN_ID must be an integer' in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()  # refused before anything was made


def test_config_and_executables_are_found_in_a_colcon_install_space(tmp_path, monkeypatch):
    # colcon puts config in install/vsa_ros/share/vsa_ros and executables in lib/vsa_ros.
    prefix = tmp_path / 'install' / 'vsa_ros'
    (prefix / 'share' / 'vsa_ros' / 'config').mkdir(parents=True)
    (prefix / 'share' / 'vsa_ros' / 'config' / 'only_installed.xml').write_text('<x/>')
    tool = prefix / 'lib' / 'vsa_ros' / 'vsa_only_installed'
    tool.parent.mkdir(parents=True)
    tool.write_text('#!/bin/sh\n')
    tool.chmod(0o755)
    with pytest.raises(settings.DemoError):
        settings.find_executable('vsa_only_installed')
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'/nonexistent:{prefix}')
    assert settings.find_executable('vsa_only_installed') == tool
    assert settings.find_config('only_installed.xml') == \
        prefix / 'share' / 'vsa_ros' / 'config' / 'only_installed.xml'
