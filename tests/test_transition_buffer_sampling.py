"""TransitionBuffer sampling: uniform with replacement, seeded, reproducible."""

import numpy as np
from scipy import stats

from rsd._core import TransitionBuffer


def filled(capacity, n_paths, t, seed, path_factory):
    buf = TransitionBuffer(capacity, 2, 1, 1, seed=seed)
    for p in range(n_paths):
        buf.add_path(*path_factory(t, 2, 1, 1, tag=p))
    return buf


def test_uniform_over_slots_chi_square(path_factory):
    buf = filled(200, 10, 20, seed=123, path_factory=path_factory)
    draws = np.concatenate([buf.sample(1000)["obs"][:, 0] for _ in range(40)])
    counts = np.unique(np.round(draws), return_counts=True)[1]
    assert len(counts) == 200  # every slot is reachable
    chi2, p = stats.chisquare(counts)
    assert p > 0.001, f"chi-square p={p:.2e}: sampling is not uniform"


def test_uniform_after_wraparound(path_factory):
    buf = filled(100, 13, 10, seed=7, path_factory=path_factory)  # 130 into 100 slots
    draws = np.concatenate([buf.sample(1000)["obs"][:, 0] for _ in range(20)])
    tags = np.floor(draws / 1000)
    assert tags.min() == 3  # paths 0-2 were overwritten
    counts = np.unique(np.round(draws), return_counts=True)[1]
    assert len(counts) == 100
    assert stats.chisquare(counts).pvalue > 0.001


def test_same_seed_same_samples_different_seed_differs(path_factory):
    a = filled(100, 5, 20, seed=1, path_factory=path_factory)
    b = filled(100, 5, 20, seed=1, path_factory=path_factory)
    c = filled(100, 5, 20, seed=2, path_factory=path_factory)
    sa, sb, sc = a.sample(256)["obs"], b.sample(256)["obs"], c.sample(256)["obs"]
    np.testing.assert_array_equal(sa, sb)
    assert not np.array_equal(sa, sc)


def test_rng_state_roundtrip(path_factory):
    a = filled(100, 5, 20, seed=3, path_factory=path_factory)
    state = a.rng_state()
    first = a.sample(64)["obs"]
    a.set_rng_state(state)
    np.testing.assert_array_equal(a.sample(64)["obs"], first)
