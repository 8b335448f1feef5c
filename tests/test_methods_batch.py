"""Batch.from_numpy on TransitionBuffer.sample output."""

import numpy as np
import pytest
import torch

from rsd import TransitionBuffer
from rsd.batch import Batch


def test_from_transition_buffer_sample(path_factory):
    buf = TransitionBuffer(100, 3, 2, 2, seed=0)
    obs, next_obs, actions, skills, dones = path_factory(10, 3, 2, 2, tag=1.0)
    buf.add_path(obs, next_obs, actions, skills, dones)
    sample = buf.sample(16)
    batch = Batch.from_numpy(sample, "cpu")
    assert batch.size == 16
    for name in ("obs", "next_obs", "actions", "skills", "s0", "dones"):
        tensor = getattr(batch, name)
        assert tensor.dtype == torch.float32
        np.testing.assert_array_equal(tensor.numpy(), np.asarray(sample[name]).reshape(tensor.shape))
    assert batch.dones.shape == (16,)
    # s0 is the path's first observation for every transition of that path
    np.testing.assert_array_equal(batch.s0.numpy(), np.tile(obs[0], (16, 1)))


def test_missing_keys_are_named():
    with pytest.raises(KeyError, match="s0"):
        Batch.from_numpy({"obs": np.zeros((2, 3))}, "cpu")


def test_float64_input_is_converted():
    d = {k: np.zeros((4, 2)) for k in ("obs", "next_obs", "actions", "skills", "s0")}
    d["dones"] = np.zeros(4)
    batch = Batch.from_numpy(d, "cpu")
    assert batch.obs.dtype == torch.float32 and batch.dones.shape == (4,)
