"""
Crafted model and observer files are refused before anything is allocated (issue 15, 5).

Each file is built here the way an attacker would: a valid model with one member changed, a
header that claims a huge shape, a huge member that compresses to little.  Before the fix each
raised MemoryError (or took tens of seconds and GBs) instead of a ValueError.
"""

import io
import zipfile

import numpy as np
import pytest

from vsa_ros.core.joint_learner import JointLearner, load_observer_state, observer_state_path
from vsa_ros.core.lwpr import LWPR
from vsa_ros.core.npz_file import read_npz
from vsa_ros.core.stiffness_observer import StiffnessObserver, StiffnessObserverConfig

LIMITS = {'max_file_bytes': 1 << 20, 'max_member_bytes': 1 << 16, 'max_total_bytes': 1 << 18}


@pytest.fixture
def model_arrays(tmp_path):
    """Return the arrays of a saved model with a few receptive fields."""
    model = LWPR(2, 1, init_D=[[25.0, 0.0], [0.0, 25.0]])
    rng = np.random.default_rng(0)
    for x in rng.uniform(-1.0, 1.0, (200, 2)):
        model.update(x, [np.sin(x[0]) * x[1]])
    assert model.num_rfs[0] > 2
    path = tmp_path / 'good.lwpr'
    model.save(path)
    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def npy_bytes(header_shape, payload, dtype='<f8'):
    """Return .npy bytes whose header claims ``header_shape`` followed by ``payload``."""
    stream = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        stream, {'descr': dtype, 'fortran_order': False, 'shape': header_shape})
    stream.write(payload)
    return stream.getvalue()


def write_zip(path, members, compression=zipfile.ZIP_STORED):
    with zipfile.ZipFile(path, 'w', compression=compression) as archive:
        for name, data in members.items():
            archive.writestr(name + '.npy', data)


def test_a_model_claiming_1e15_receptive_fields_is_refused(tmp_path, model_arrays):
    model_arrays['num_rfs'] = np.array([10 ** 15], dtype=np.int64)
    path = tmp_path / 'j1.lwpr'
    np.savez(path.with_suffix(''), **model_arrays)
    path.with_suffix('.npz').rename(path)
    with pytest.raises(ValueError, match=r'num_rfs\[0\] = 1000000000000000'):
        LWPR.load(path)


def test_num_rfs_must_match_the_tables(tmp_path, model_arrays):
    model_arrays['num_rfs'] = model_arrays['num_rfs'] + 1
    path = tmp_path / 'j1.npz'
    np.savez(path, **model_arrays)
    with pytest.raises(ValueError, match='rf0_c has shape'):
        LWPR.load(path)


def test_a_member_claiming_a_1e6_by_1e6_shape_is_refused(tmp_path, model_arrays):
    members = {name: npy_bytes(value.shape, value.tobytes(), value.dtype.str)
               for name, value in model_arrays.items() if value.dtype.kind != 'U'}
    members['rf0_c'] = npy_bytes((1_000_000, 1_000_000), b'\0' * 64)
    members['format'] = io.BytesIO()
    np.save(members['format'], model_arrays['format'])
    members['format'] = members['format'].getvalue()
    members['params_json'] = io.BytesIO()
    np.save(members['params_json'], model_arrays['params_json'])
    members['params_json'] = members['params_json'].getvalue()
    path = tmp_path / 'j1.lwpr'
    write_zip(path, members)
    with pytest.raises(ValueError, match=r"'rf0_c' claims shape \(1000000, 1000000\)"):
        LWPR.load(path)


def test_a_huge_member_that_compresses_small_is_refused_unread(tmp_path, model_arrays):
    # 200 MiB of zeros deflate to ~200 kB: refused by its directory entry, never inflated.
    path = tmp_path / 'j1.lwpr'
    with zipfile.ZipFile(path, 'w', compression=zipfile.ZIP_DEFLATED) as archive:
        for name, value in model_arrays.items():
            stream = io.BytesIO()
            np.save(stream, value)
            archive.writestr(name + '.npy', stream.getvalue())
        with archive.open('rf0_c_extra.npy', 'w', force_zip64=True) as member:
            chunk = bytes(1 << 20)
            for _ in range(200):
                member.write(chunk)
    assert path.stat().st_size < 2 << 20
    with pytest.raises(ValueError, match="unknown member 'rf0_c_extra'"):
        LWPR.load(path)


def test_a_known_member_bigger_than_the_limit_is_refused_unread(tmp_path):
    path = tmp_path / 'big.npz'
    with zipfile.ZipFile(path, 'w', compression=zipfile.ZIP_DEFLATED) as archive:
        with archive.open('table.npy', 'w') as member:
            member.write(npy_bytes((1 << 17,), b''))
            member.write(bytes(8 << 17))
    with pytest.raises(ValueError, match="member 'table' holds"):
        read_npz(path, **LIMITS)


@pytest.mark.parametrize('members, words', [
    ({'a': npy_bytes((4,), b'\0' * 8)}, 'does not fit'),         # header says 32 bytes, has 8
    ({'a': npy_bytes((2,), b'\0' * 16, dtype='|O')}, 'Python objects'),
    ({'a': b'not an npy at all'}, 'magic string is not correct'),
])
def test_inconsistent_members_are_refused(tmp_path, members, words):
    path = tmp_path / 'x.npz'
    write_zip(path, members)
    with pytest.raises(ValueError, match=words):
        read_npz(path, **LIMITS)


def test_a_file_beyond_the_size_limit_is_refused_before_it_is_read(tmp_path):
    path = tmp_path / 'x.npz'
    path.write_bytes(bytes((1 << 20) + 1))
    with pytest.raises(ValueError, match='more than the 1048576 accepted'):
        read_npz(path, **LIMITS)


def test_a_valid_file_reads_back_exactly(tmp_path):
    path = tmp_path / 'x.npz'
    values = {'a': np.arange(12.0).reshape(3, 4), 'b': np.asfortranarray(np.eye(3)),
              'name': np.array('text'), 'n': np.array(7, dtype=np.int64)}
    np.savez(path, **values)
    read = read_npz(path, **LIMITS)
    assert sorted(read) == sorted(values)
    for key, value in values.items():
        np.testing.assert_array_equal(read[key], value)
        assert read[key].dtype == value.dtype


def test_an_observer_file_with_a_huge_claimed_table_is_refused(tmp_path):
    model_path = tmp_path / 'j1.lwpr'
    JointLearner().model.save(model_path)
    write_zip(observer_state_path(model_path),
              {'bins': npy_bytes((1_000_000, 1_000_000), b'\0' * 64)})
    observer = StiffnessObserver(StiffnessObserverConfig(torque_constant=1.0))
    with pytest.raises(ValueError, match='claims shape'):
        load_observer_state(model_path, observer)
