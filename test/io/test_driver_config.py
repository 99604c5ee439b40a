"""DriverConfig on its own: defaults, derived values and every refusal naming its parameter."""

import dataclasses
import os

import pytest

from vsa_ros.core.parameter_spec import settings_of
from vsa_ros.io.driver_config import DriverConfig


def test_defaults_and_derived_values():
    config = DriverConfig(port='loop://')
    assert config.device_ids == (1,)
    assert config.joint_names == ('qbmove1',)
    assert config.rate == 100.0 and config.period == pytest.approx(0.01)
    assert config.retries == 2 and config.attempts == 3
    assert config.watchdog == 0.5 and config.watchdog_centiseconds == 50
    assert config.motor_limits == (-2.876, 2.876)
    assert DriverConfig(port='loop://', watchdog=5.0).watchdog_centiseconds == 500
    assert DriverConfig(port='loop://', watchdog=0.0).watchdog_centiseconds == 0
    # Arrays given as lists (as ROS hands them over) are stored as tuples.
    config = DriverConfig(port='loop://', device_ids=[3, 4], joint_names=['a', 'b'],
                          motor_limits=[-1, 1])
    assert config.device_ids == (3, 4) and config.joint_names == ('a', 'b')
    assert config.motor_limits == (-1.0, 1.0)


def test_the_config_is_frozen():
    config = DriverConfig(port='loop://')
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.rate = 50.0


@pytest.mark.parametrize('changes, error, words', [
    ({'port': ''}, ValueError, 'port is required'),
    ({'port': '   '}, ValueError, 'port is required'),
    ({'device_ids': ()}, ValueError, 'device_ids must list'),
    ({'device_ids': (0,)}, ValueError, 'device_ids must be in 1..255'),
    ({'device_ids': (1, 1)}, ValueError, 'device_ids must be unique'),
    ({'device_ids': (1.0,)}, TypeError, 'device_ids'),
    ({'joint_names': ('a', 'b')}, ValueError, 'one name per device ID'),
    ({'joint_names': ('a/b',)}, ValueError, 'joint_names'),
    ({'joint_naming': 'ros2_control'}, ValueError, 'ros2_control'),
    ({'baudrate': 2_000_000.0}, TypeError, 'baudrate must be an int'),
    ({'baudrate': 4800}, ValueError, r'baudrate must be in 9600\.\.12000000'),
    ({'rate': 0.05}, ValueError, r'rate must be in \[0.1, 2000.0\]'),
    ({'rate': float('nan')}, ValueError, 'rate'),
    ({'rate': '100'}, TypeError, 'rate must be a number'),
    ({'timeout': 2.0}, ValueError, 'timeout'),
    ({'retries': 11}, ValueError, r'retries must be in 0\.\.10'),
    ({'retries': True}, TypeError, 'retries must be an int'),
    ({'motor_limits': (1.0, -1.0)}, ValueError, 'motor_limits must satisfy'),
    ({'motor_limits': (-4.0, 1.0)}, ValueError, 'motor_limits must satisfy'),
    ({'motor_limits': (0.0,)}, ValueError, r'motor_limits must be \[low, high\]'),
    ({'motor_limits': (float('nan'), 1.0)}, ValueError, 'motor_limits must be finite'),
    ({'read_currents': 1}, TypeError, 'read_currents must be a bool'),
    ({'use_ack': 'yes'}, TypeError, 'use_ack must be a bool'),
    ({'watchdog': 6.0}, ValueError, 'watchdog'),
    # The cycle is what feeds the firmware watchdog: shorter than 3 cycles would trip it.
    ({'watchdog': 0.02}, ValueError, 'at least 3 cycle periods'),
    ({'reconnect_period': 0.0}, ValueError, 'reconnect_period'),
    ({'diagnostics_period': 61.0}, ValueError, 'diagnostics_period'),
    ({'cpu_affinity': (0.5,)}, ValueError, 'ints'),
    ({'autostart': 'true'}, TypeError, 'autostart must be a bool'),
])
def test_refusals_name_the_parameter(changes, error, words):
    with pytest.raises(error, match=words):
        DriverConfig(**{'port': 'loop://', **changes})


def test_a_cpu_the_process_may_not_use_is_refused():
    with pytest.raises(ValueError, match=r'CPU\(s\) \[4096\].*allowed: \['):
        DriverConfig(port='loop://', cpu_affinity=(0, 4096))
    cpu = max(os.sched_getaffinity(0))
    assert DriverConfig(port='loop://', cpu_affinity=[cpu, cpu]).cpu_affinity == (cpu,)


def test_a_watchdog_of_three_cycles_is_accepted_at_a_high_rate():
    assert DriverConfig(port='loop://', rate=1000.0, watchdog=0.004).watchdog == 0.004


def test_every_field_is_a_documented_parameter_whose_default_is_within_its_bounds():
    fields = dataclasses.fields(DriverConfig)
    specs = {field.name: spec for field, spec in settings_of(DriverConfig)}
    assert [f.name for f in fields] == list(specs)
    for field in fields:
        spec = specs[field.name]
        assert spec.description and spec.read_only, field.name
        if spec.required:
            assert field.default is dataclasses.MISSING
            continue
        values = field.default if isinstance(field.default, tuple) else (field.default,)
        if spec.bounds is not None:
            assert all(spec.bounds[0] <= v <= spec.bounds[1] for v in values), field.name
