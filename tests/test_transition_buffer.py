"""TransitionBuffer: storage, s0 per path, FIFO overwrite order."""

import numpy as np

from rsd._core import TransitionBuffer

KEYS = ["obs", "next_obs", "actions", "skills", "s0", "dones"]


def test_sample_returns_float32_columns(path_factory):
    buf = TransitionBuffer(100, 5, 2, 3, seed=0)
    buf.add_path(*path_factory(20, 5, 2, 3, tag=1))
    batch = buf.sample(64)
    assert list(batch) == KEYS
    shapes = {"obs": (64, 5), "next_obs": (64, 5), "actions": (64, 2), "skills": (64, 3), "s0": (64, 5), "dones": (64,)}
    for k, shape in shapes.items():
        assert batch[k].dtype == np.float32 and batch[k].shape == shape, k
        assert batch[k].flags.c_contiguous and batch[k].flags.writeable


def test_rows_stay_consistent_and_s0_is_first_obs(path_factory):
    buf = TransitionBuffer(1000, 4, 2, 2, seed=1)
    paths = [path_factory(30, 4, 2, 2, tag=p) for p in range(5)]
    for p in paths:
        buf.add_path(*p)
    assert len(buf) == 150 and buf.paths_added == 5
    b = buf.sample(500)
    tag = np.floor(b["obs"][:, 0] / 1000)
    step = b["obs"][:, 0] - tag * 1000
    np.testing.assert_allclose(b["next_obs"], b["obs"] + 1)
    np.testing.assert_allclose(b["actions"][:, 0], -b["obs"][:, 0].round())
    np.testing.assert_array_equal(b["skills"][:, 0], tag)
    np.testing.assert_array_equal(b["dones"], (np.round(step) == 29).astype(np.float32))
    for i in range(500):
        np.testing.assert_array_equal(b["s0"][i], paths[int(tag[i])][0][0])


def test_fifo_overwrites_the_oldest_transitions(path_factory):
    buf = TransitionBuffer(50, 3, 1, 1, seed=2)
    for p in range(7):  # 7 paths of 10 = 70 transitions into 50 slots
        buf.add_path(*path_factory(10, 3, 1, 1, tag=p))
    assert len(buf) == 50
    everything = buf.get(np.arange(50))
    order = np.array([buf.age_order(i) for i in range(50)])
    assert sorted(order) == list(range(50))
    by_age = everything["obs"][np.argsort(order), 0]
    # The survivors are paths 2..6 in insertion order, each 10 steps.
    expected = np.concatenate([p * 1000 + np.arange(10) for p in range(2, 7)])
    np.testing.assert_allclose(by_age, expected, atol=1e-3)
    # Each survivor keeps its own s0 even though older paths were dropped.
    np.testing.assert_allclose(everything["s0"][:, 0], np.floor(everything["obs"][:, 0] / 1000) * 1000, atol=1e-3)


def test_skill_per_path_broadcasts_and_bool_dones(path_factory):
    buf = TransitionBuffer(100, 3, 2, 2)
    obs, nxt, act, skills, dones = path_factory(10, 3, 2, 2, tag=4)
    buf.add_path(obs, nxt, act, skills[0], dones.astype(bool))
    b = buf.get(np.arange(10))
    np.testing.assert_array_equal(b["skills"], np.tile(skills[0], (10, 1)))
    np.testing.assert_array_equal(b["dones"], dones)


def test_add_paths_matches_repeated_add_path(path_factory):
    paths = [path_factory(12, 3, 2, 2, tag=p) for p in range(4)]
    one = TransitionBuffer(40, 3, 2, 2, seed=5)
    for p in paths:
        one.add_path(*p)
    many = TransitionBuffer(40, 3, 2, 2, seed=5)
    stacked = [np.stack([p[i] for p in paths]) for i in range(5)]
    stacked[3] = stacked[3][:, 0]  # one skill per path
    many.add_paths(*stacked)
    assert len(one) == len(many) == 40
    a, b = one.sample(256), many.sample(256)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_float64_input_is_converted(path_factory):
    buf = TransitionBuffer(10, 3, 2, 2)
    buf.add_path(*[x.astype(np.float64) for x in path_factory(5, 3, 2, 2, tag=1)])
    assert buf.sample(3)["obs"].dtype == np.float32


def test_clear_and_repr(path_factory):
    buf = TransitionBuffer(10, 3, 2, 2)
    buf.add_path(*path_factory(5, 3, 2, 2, tag=1))
    assert "len=5" in repr(buf)
    buf.clear()
    assert len(buf) == 0
    assert buf.capacity == 10 and buf.obs_dim == 3 and buf.action_dim == 2 and buf.skill_dim == 2


def test_the_batch_keys_are_defined_once_in_the_core():
    from rsd.batch import FIELDS

    assert TransitionBuffer.FIELDS == tuple(KEYS) == FIELDS
    buf = TransitionBuffer(10, 3, 2, 2)
    z = np.zeros((4, 3), np.float32)
    buf.add_path(z, z, np.zeros((4, 2), np.float32), np.zeros(2, np.float32), np.zeros(4, np.float32))
    assert tuple(buf.sample(3)) == TransitionBuffer.FIELDS
