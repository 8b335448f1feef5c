"""TransitionBuffer refuses bad input with errors that name the argument."""

import numpy as np
import pytest

from rsd._core import TransitionBuffer


@pytest.mark.parametrize("arg", ["capacity", "obs_dim", "action_dim", "skill_dim"])
@pytest.mark.parametrize("value", [0, -3])
def test_non_positive_sizes(arg, value):
    kwargs = dict(capacity=10, obs_dim=3, action_dim=2, skill_dim=2)
    kwargs[arg] = value
    with pytest.raises(ValueError, match=arg):
        TransitionBuffer(**kwargs)


def test_bad_seed():
    with pytest.raises(ValueError, match="seed"):
        TransitionBuffer(10, 3, 2, 2, seed=-1)


def test_huge_capacity_is_refused_not_aborted():
    with pytest.raises(MemoryError, match="capacity"):
        TransitionBuffer(2**62, 29, 8, 4)


@pytest.fixture
def buf():
    return TransitionBuffer(100, 3, 2, 2)


@pytest.fixture
def good(path_factory):
    return list(path_factory(10, 3, 2, 2, tag=1))


NAMES = ["obs", "next_obs", "actions", "skills", "dones"]


@pytest.mark.parametrize("i", range(5))
def test_wrong_shape_names_the_argument(buf, good, i):
    args = list(good)
    args[i] = args[i][:-1] if i == 4 else args[i][:, :1]
    with pytest.raises(ValueError, match=NAMES[i]):
        buf.add_path(*args)
    assert len(buf) == 0


@pytest.mark.parametrize("i", range(5))
def test_nan_and_inf_are_refused(buf, good, i):
    for bad in [np.nan, np.inf]:
        args = [a.copy() for a in good]
        args[i].flat[3] = bad
        with pytest.raises(ValueError, match=f"{NAMES[i]}: contains NaN or inf"):
            buf.add_path(*args)
    assert len(buf) == 0


@pytest.mark.parametrize("i", range(4))
def test_wrong_dtype_and_type(buf, good, i):
    args = list(good)
    args[i] = args[i].astype(np.int32)
    with pytest.raises(TypeError, match=NAMES[i]):
        buf.add_path(*args)
    args[i] = good[i].tolist()
    with pytest.raises(TypeError, match=NAMES[i]):
        buf.add_path(*args)


def test_empty_path(buf):
    with pytest.raises(ValueError, match="obs: a path needs at least one transition"):
        buf.add_path(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32),
                     np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32), np.zeros(0, np.float32))


def test_sampling_errors(buf, good):
    with pytest.raises(ValueError, match="empty buffer"):
        buf.sample(4)
    buf.add_path(*good)
    for bad in [0, -1]:
        with pytest.raises(ValueError, match="batch_size"):
            buf.sample(bad)
    with pytest.raises(ValueError, match="indices"):
        buf.get(np.array([10]))
    with pytest.raises(ValueError, match="indices"):
        buf.get(np.array([-1]))
    with pytest.raises(TypeError, match="indices"):
        buf.get(np.array([0.5]))


def test_batched_add_is_all_or_nothing(buf, good):
    stacked = [np.stack([a, a]) for a in good]
    stacked[0][1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="obs"):
        buf.add_paths(*stacked)
    assert len(buf) == 0
