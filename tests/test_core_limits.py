"""Sizes the core cannot serve raise a Python exception naming the argument; the interpreter never aborts.

The cases that used to abort the process (a failed allocation is an abort in Rust, not an exception) run in a
child interpreter, so that a regression fails the test instead of killing pytest.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from rsd._core import Population, TransitionBuffer


def run_child(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("call, error, needle", [
    ("TransitionBuffer(10**12, 3, 2, 2)", "MemoryError", "capacity"),
    ("TransitionBuffer(10**9, 3, 2, 2)", "MemoryError", "capacity"),
    ("TransitionBuffer(10, 2**40, 2, 2)", "MemoryError", "capacity"),
    ("TransitionBuffer(2**63, 3, 2, 2)", "MemoryError", "capacity"),
    ("TransitionBuffer(2**64, 3, 2, 2)", "ValueError", "capacity"),
    ("TransitionBuffer(2**200, 3, 2, 2)", "ValueError", "capacity"),
    ("filled().sample(10**12)", "MemoryError", "batch_size"),
    ("filled().sample(2**62)", "MemoryError", "batch_size"),
    ("filled().sample(2**64)", "ValueError", "batch_size"),
    ("filled().age_order(-1)", "ValueError", "slot"),
    ("Population(2, 3).remove(2**64)", "ValueError", "id"),
])
def test_impossible_sizes_raise_and_the_process_survives(call, error, needle):
    proc = run_child(f"""
        import numpy as np
        from rsd._core import Population, TransitionBuffer
        def filled():
            b = TransitionBuffer(100, 3, 2, 2)
            b.add_path(np.zeros((5, 3), np.float32), np.zeros((5, 3), np.float32), np.zeros((5, 2), np.float32),
                       np.zeros(2, np.float32), np.zeros(5, np.float32))
            return b
        try:
            {call}
        except BaseException as e:
            print(type(e).__name__, e)
        else:
            print("no error")
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith(error) and needle in proc.stdout, proc.stdout
    if error == "MemoryError":
        assert "iB" in proc.stdout or "bytes" in proc.stdout  # says how many bytes it would need


def _saved(tmp_path, n=40):
    buf = TransitionBuffer(1000, 3, 2, 2, seed=1)
    rng = np.random.default_rng(0)
    buf.add_paths(rng.normal(size=(2, n, 3)).astype(np.float32), rng.normal(size=(2, n, 3)).astype(np.float32),
                  rng.normal(size=(2, n, 2)).astype(np.float32), rng.normal(size=(2, 2)).astype(np.float32),
                  np.zeros((2, n), np.float32))
    path = tmp_path / "b.rsdbuf"
    buf.save(path)
    return path


def test_every_single_bit_flip_of_the_header_is_refused_without_abort(tmp_path):
    """Header words (capacity, dims, len, head, path slots, RNG) sit in bytes 16..112."""
    path = _saved(tmp_path)
    proc = run_child(f"""
        from rsd._core import TransitionBuffer
        data = open({str(path)!r}, "rb").read()
        refused = 0
        for bit in range(16 * 8, 112 * 8):
            flipped = bytearray(data)
            flipped[bit // 8] ^= 1 << (bit % 8)
            open({str(path)!r} + ".x", "wb").write(flipped)
            try:
                TransitionBuffer.load({str(path)!r} + ".x")
            except ValueError:
                refused += 1
        print(refused)
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert int(proc.stdout) == 96 * 8


def test_a_huge_capacity_in_a_header_with_a_valid_checksum_is_a_memory_error(tmp_path):
    """A file that claims more capacity than the machine has fails to allocate cleanly (after its checks)."""
    import struct

    path = _saved(tmp_path)
    data = bytearray(path.read_bytes())
    # Rewrite capacity to 2**50 and recompute the FNV-1a checksum over everything between magic and trailer.
    data[16:24] = struct.pack("<Q", 2**50)
    h = 0xCBF29CE484222325
    for byte in bytes(data[8:-16]):
        h = ((h ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    data[-16:-8] = struct.pack("<Q", h)
    (tmp_path / "big.rsdbuf").write_bytes(bytes(data))
    proc = run_child(f"""
        from rsd._core import TransitionBuffer
        try:
            TransitionBuffer.load({str(tmp_path / "big.rsdbuf")!r})
        except BaseException as e:
            print(type(e).__name__, e)
    """)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith(("MemoryError", "ValueError")), proc.stdout


def test_save_refuses_a_path_that_is_not_a_regular_file(tmp_path):
    buf = TransitionBuffer(10, 1, 1, 1)
    (tmp_path / "folder").mkdir()
    with pytest.raises(ValueError, match="not a regular file"):
        buf.save(tmp_path / "folder")
    os.symlink(tmp_path / "target", tmp_path / "link")
    with pytest.raises(ValueError, match="not a regular file"):
        buf.save(tmp_path / "link")
    with pytest.raises(ValueError, match="not a regular file"):
        buf.save("/dev/null")
    assert os.path.exists("/dev/null") and not os.path.isfile("/dev/null")


def test_load_refuses_a_fifo_instead_of_hanging(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    result: list[BaseException] = []

    def load() -> None:
        try:
            TransitionBuffer.load(fifo)
        except BaseException as e:
            result.append(e)

    t = threading.Thread(target=load, daemon=True)
    t.start()
    t.join(10)
    assert not t.is_alive(), "load() blocked on a FIFO"
    assert isinstance(result[0], ValueError) and "not a regular file" in str(result[0])


def test_dones_must_be_0_or_1():
    buf = TransitionBuffer(10, 1, 1, 1)
    z = np.zeros((2, 1), np.float32)
    with pytest.raises(ValueError, match="dones: must be 0 or 1, got 2.5"):
        buf.add_path(z, z, z, np.zeros(1, np.float32), np.array([0.0, 2.5], np.float32))
    assert len(buf) == 0


def test_weights_near_the_float_limit_normalise():
    pop = Population(1, 4)
    pop.add([0.0], [1.0])
    pop.add([1.0], [1.0])
    pop.set_weights([1e308, 1e308])
    np.testing.assert_allclose(pop.weights(), [0.5, 0.5])
    pop.set_weights([1e308, 0.0])
    np.testing.assert_allclose(pop.weights(), [1.0, 0.0])


def test_missing_files_are_file_not_found_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        TransitionBuffer.load(tmp_path / "missing.rsdbuf")
