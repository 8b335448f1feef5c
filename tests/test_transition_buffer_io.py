"""TransitionBuffer save/load: round trip, resume exactness, refusal of bad files."""

import os

import numpy as np
import pytest

from rsd._core import TransitionBuffer


def fill(buf, path_factory, tags):
    for p in tags:
        buf.add_path(*path_factory(25, 4, 2, 3, tag=p))


def test_roundtrip_preserves_contents_and_fifo(tmp_path, path_factory):
    buf = TransitionBuffer(60, 4, 2, 3, seed=11)
    fill(buf, path_factory, range(4))  # wraps
    f = tmp_path / "buffer.rsdbuf"
    buf.save(f)
    loaded = TransitionBuffer.load(str(f))
    assert (len(loaded), loaded.capacity, loaded.paths_added) == (len(buf), 60, 4)
    idx = np.arange(60)
    a, b = buf.get(idx), loaded.get(idx)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    assert [buf.age_order(i) for i in idx] == [loaded.age_order(i) for i in idx]


def test_resumed_buffer_samples_exactly_like_uninterrupted(tmp_path, path_factory):
    """Run A: add, sample, add, sample. Run B: same but saved and reloaded in the middle."""
    a = TransitionBuffer(80, 4, 2, 3, seed=5)
    fill(a, path_factory, range(3))
    a.sample(32)
    f = tmp_path / "mid.rsdbuf"
    a.save(f)
    b = TransitionBuffer.load(f)
    for step in range(5):
        fill(a, path_factory, [10 + step])
        fill(b, path_factory, [10 + step])
        sa, sb = a.sample(128), b.sample(128)
        for k in sa:
            np.testing.assert_array_equal(sa[k], sb[k])


def test_save_is_atomic_and_leaves_no_temp_files(tmp_path, path_factory):
    buf = TransitionBuffer(30, 4, 2, 3)
    fill(buf, path_factory, [1])
    f = tmp_path / "b.rsdbuf"
    buf.save(f)
    buf.save(f)  # overwrite in place
    assert sorted(os.listdir(tmp_path)) == ["b.rsdbuf"]


def test_empty_buffer_roundtrip(tmp_path):
    buf = TransitionBuffer(10, 2, 1, 1)
    buf.save(tmp_path / "e")
    loaded = TransitionBuffer.load(tmp_path / "e")
    assert len(loaded) == 0
    with pytest.raises(ValueError, match="empty"):
        loaded.sample(1)


@pytest.fixture
def saved(tmp_path, path_factory):
    buf = TransitionBuffer(40, 4, 2, 3, seed=1)
    fill(buf, path_factory, range(2))
    f = tmp_path / "buf.rsdbuf"
    buf.save(f)
    return f


def test_truncated_file_is_refused(saved):
    data = saved.read_bytes()
    for cut in [4, 40, len(data) // 2, len(data) - 1]:
        saved.write_bytes(data[:cut])
        with pytest.raises(ValueError, match="truncated|magic"):
            TransitionBuffer.load(saved)


def test_corrupted_file_is_refused(saved):
    data = bytearray(saved.read_bytes())
    data[len(data) // 2] ^= 0x55
    saved.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="corrupt"):
        TransitionBuffer.load(saved)


def test_foreign_and_future_files_are_refused(saved, tmp_path):
    other = tmp_path / "other.npy"
    np.save(other, np.zeros(10))
    with pytest.raises(ValueError, match="not an rsd TransitionBuffer"):
        TransitionBuffer.load(other)
    data = bytearray(saved.read_bytes())
    data[8] = 99  # version field
    saved.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="version 99"):
        TransitionBuffer.load(saved)


def test_missing_file_and_bad_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="No such file"):
        TransitionBuffer.load(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="could not save"):
        TransitionBuffer(5, 1, 1, 1).save(tmp_path / "missing-dir" / "b")
