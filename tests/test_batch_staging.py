"""The staged host→device copy of a minibatch (rsd.batch.stage: one packed buffer, pinned on CUDA) gives the
plain copies' values, bit for bit, in every shape and dtype the buffer samples."""

from __future__ import annotations

import numpy as np
import torch

from rsd.batch import FIELDS, Batch, stage


def _sample(rng: np.random.Generator, n: int, pixels: bool) -> dict[str, np.ndarray]:
    obs_shape = (n, 64 * 64 * 9) if pixels else (n, 29)
    obs = rng.integers(0, 256, obs_shape, dtype=np.uint8) if pixels else rng.standard_normal(obs_shape).astype(np.float32)
    nxt = rng.integers(0, 256, obs_shape, dtype=np.uint8) if pixels else rng.standard_normal(obs_shape).astype(np.float32)
    return {"obs": obs, "next_obs": nxt, "actions": rng.uniform(-1, 1, (n, 8)).astype(np.float32),
            "skills": rng.standard_normal((n, 4)).astype(np.float32), "s0": rng.standard_normal(obs_shape[:1] + (29,)),
            "dones": (rng.random((n, 1)) < 0.1).astype(np.float32)}


def test_staged_and_plain_copies_agree_bit_for_bit():
    rng = np.random.default_rng(0)
    for pixels in (False, True):
        arrays = _sample(rng, 37, pixels)
        staged = Batch.from_numpy(arrays, "cpu", staged=True)
        plain = Batch.from_numpy(arrays, "cpu", staged=False)
        for k in FIELDS:
            a, b = getattr(staged, k), getattr(plain, k)
            assert a.dtype == b.dtype == torch.float32 and a.shape == b.shape, k
            assert torch.equal(a, b), k
        assert staged.dones.shape == (37,)


def test_stage_keeps_the_order_and_casts_float64_to_float32():
    arrays = {"a": np.arange(6, dtype=np.float64).reshape(2, 3), "b": np.ones((4,), np.float32)}
    out = stage(arrays, torch.device("cpu"), pin=False)
    assert list(out) == ["a", "b"] and out["a"].dtype == torch.float32
    assert out["a"].tolist() == [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]] and out["b"].tolist() == [1.0] * 4
