"""Settings dataclasses: kinds inferred from defaults, scalar checks naming the setting."""

import dataclasses

import pytest

from vsa_ros.core.parameter_spec import check_settings, Setting, setting, settings_of


@dataclasses.dataclass(frozen=True)
class Example:
    port: str = setting(description='Port.', kind='string', required='give a port')
    rate: float = setting(100.0, 'Cycle rate.', unit='Hz', bounds=(0.1, 2000.0))
    retries: int = setting(2, 'Extra attempts.', bounds=(0, 10))
    flag: bool = setting(True, 'A switch.', read_only=False)
    ids: tuple[int, ...] = setting((1,), 'Board IDs.')
    names: tuple[str, ...] = setting((), 'Names.', kind='string_array', unset=True)
    not_a_setting: int = 0

    def __post_init__(self):
        check_settings(self)


def test_kinds_are_inferred_from_defaults_and_fields_without_setting_are_skipped():
    specs = {field.name: spec for field, spec in settings_of(Example)}
    assert list(specs) == ['port', 'rate', 'retries', 'flag', 'ids', 'names']
    assert [s.kind for s in specs.values()] == [
        'string', 'double', 'integer', 'bool', 'integer_array', 'string_array']
    assert specs['port'].declared_without_value and specs['names'].declared_without_value
    assert not specs['rate'].declared_without_value
    assert not specs['flag'].read_only and specs['rate'].read_only
    # No default for a required setting: the dataclass itself needs the value.
    with pytest.raises(TypeError):
        Example()


def test_the_ros_description_carries_the_unit():
    assert Setting('Cycle rate.', 'double', unit='Hz').ros_description() == 'Cycle rate [Hz].'
    assert Setting('Cycle rate', 'double', unit='Hz').ros_description() == 'Cycle rate [Hz]'
    assert Setting('Count.', 'integer').ros_description() == 'Count.'


@pytest.mark.parametrize('changes, error, words', [
    ({'rate': 0.01}, ValueError, r'rate must be in \[0.1, 2000.0\], got 0.01'),
    ({'rate': float('inf')}, ValueError, 'rate must be in'),
    ({'rate': True}, TypeError, 'rate must be a number'),
    ({'retries': 11}, ValueError, r'retries must be in 0\.\.10, got 11'),
    ({'retries': 2.0}, TypeError, 'retries must be an int'),
    ({'flag': 1}, TypeError, 'flag must be a bool'),
    ({'port': 3}, TypeError, 'port must be a str'),
])
def test_scalar_refusals_name_the_setting(changes, error, words):
    with pytest.raises(error, match=words):
        Example(**{'port': 'p', **changes})


def test_bounds_are_inclusive_and_an_int_passes_for_a_double():
    assert Example(port='p', rate=2000, retries=10).rate == 2000


def test_malformed_settings_are_refused_when_declared():
    with pytest.raises(ValueError, match='kind'):
        setting(1, 'x', kind='float')
    with pytest.raises(ValueError, match='bounds'):
        setting(1.0, 'x', bounds=(2.0, 1.0))
    with pytest.raises(ValueError, match='give kind='):
        setting((), 'an empty array says nothing of its element type')
