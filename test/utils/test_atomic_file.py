"""Tests for lpv_ident.utils.atomic_file and state_archive: replace, fallback, checksum."""

import os

from lpv_ident.utils.atomic_file import previous_path, remove_stale_temporaries, write_atomic
from lpv_ident.utils.state_archive import encode_state, read_state, StateError, write_state
import numpy as np
import pytest


def test_the_replaced_content_is_kept_as_the_fallback(tmp_path):
    path = tmp_path / 'file.bin'
    write_atomic(path, b'one')
    assert path.read_bytes() == b'one' and not previous_path(path).exists()
    write_atomic(path, b'two')
    write_atomic(path, b'three')
    assert path.read_bytes() == b'three' and previous_path(path).read_bytes() == b'two'
    # Two names, two files: rewriting one never changes the other.
    assert os.stat(path).st_ino != os.stat(previous_path(path)).st_ino


def test_temporaries_of_a_killed_writer_are_removed_by_the_next_write(tmp_path):
    path = tmp_path / 'file.bin'
    stale = tmp_path / '.file.bin.tmp-new-99999'
    stale.write_bytes(b'half')
    assert remove_stale_temporaries(path) == 1 and not stale.exists()
    stale.write_bytes(b'half')
    write_atomic(path, b'whole')
    assert not stale.exists() and sorted(p.name for p in tmp_path.iterdir()) == ['file.bin']


def test_a_state_round_trips_and_any_change_is_caught(tmp_path):
    path = tmp_path / 'state.npz'
    arrays = {'a': np.arange(6.0).reshape(2, 3), 'n': np.array([3, 4], dtype=np.int64)}
    write_state(path, {'format': 7, 'note': 'x'}, arrays)
    meta, back = read_state(path)
    assert meta['format'] == 7 and meta['arrays'] == ['a', 'n']
    for name in arrays:
        np.testing.assert_array_equal(back[name], arrays[name])
        assert back[name].dtype == arrays[name].dtype
    assert np.load(path)['a'].shape == (2, 3)   # still a plain .npz
    data = bytearray(path.read_bytes())
    data[data.index(np.arange(6.0).tobytes()) + 3] ^= 1
    path.write_bytes(bytes(data))
    with pytest.raises(StateError, match='damaged|checksum'):
        read_state(path)


def test_an_array_may_not_take_the_metadata_name():
    with pytest.raises(ValueError, match='meta'):
        encode_state({}, {'meta': np.zeros(1)})
