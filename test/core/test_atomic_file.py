"""Atomic writes replace the whole file or nothing, and leave no temporary files behind."""

import os

import pytest

from vsa_ros.core.atomic_file import (
    remove_stale_temporaries, write_bytes_atomically, write_text_atomically)


def test_new_content_replaces_the_old(tmp_path):
    target = tmp_path / 'model.bin'
    target.write_bytes(b'old')
    write_bytes_atomically(target, b'new content')
    assert target.read_bytes() == b'new content'
    assert os.listdir(tmp_path) == ['model.bin']


def test_a_failed_write_leaves_the_target_and_no_temporary_file(tmp_path):
    target = tmp_path / 'model.bin'
    target.write_bytes(b'old')
    with pytest.raises(TypeError):
        write_bytes_atomically(target, 'not bytes')
    assert target.read_bytes() == b'old'
    assert os.listdir(tmp_path) == ['model.bin']


def test_text_is_written_as_utf8(tmp_path):
    target = tmp_path / 'summary.json'
    write_text_atomically(target, '{"k": "N·m/rad"}')
    assert target.read_text(encoding='utf-8') == '{"k": "N·m/rad"}'


def test_a_missing_directory_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_bytes_atomically(tmp_path / 'absent' / 'model.bin', b'x')


def test_leftovers_of_a_killed_save_are_removed_and_nothing_else(tmp_path):
    target = tmp_path / 'j1.lwpr'
    target.write_bytes(b'model')
    leftovers = [tmp_path / '.j1.lwpr-a8x1_k.tmp', tmp_path / '.j1.lwpr-zz.tmp']
    kept = [tmp_path / '.j2.lwpr-a8x1_k.tmp', tmp_path / 'j1.lwpr.tmp',
            tmp_path / '.j1.lwpr-notes.txt']
    for path in leftovers + kept:
        path.write_bytes(b'partial')
    removed = remove_stale_temporaries(target)
    assert sorted(removed) == sorted(str(p) for p in leftovers)
    assert sorted(os.listdir(tmp_path)) == sorted(['j1.lwpr'] + [p.name for p in kept])
    assert remove_stale_temporaries(tmp_path / 'absent' / 'x.lwpr') == []
