"""rsd._core.Population: the skill-generator population P_z (docs/reference.md §7.2-7.4)."""

from __future__ import annotations

import copy
import json
import pickle

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy import stats

from rsd._core import Population

LOG_2PI_E = np.log(2.0 * np.pi * np.e)


def make_population(
    means: np.ndarray, stds: np.ndarray, weights: np.ndarray | None = None, max_size: int | None = None
) -> Population:
    """A population holding exactly these components (dedup off so nothing is dropped)."""
    k, d = means.shape
    pop = Population(d, max_size or k, dedup_threshold=0.0)
    for m, s in zip(means, stds):
        assert pop.add(m, s) is not None
    if weights is not None:
        pop.set_weights(weights)
    return pop


def torch_mixture(pop: Population) -> torch.distributions.MixtureSameFamily:
    d = torch.distributions
    return d.MixtureSameFamily(
        d.Categorical(probs=torch.from_numpy(pop.weights())),
        d.Independent(d.Normal(torch.from_numpy(pop.means()), torch.from_numpy(pop.stds())), 1),
    )


@st.composite
def mixtures_and_points(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    k = draw(st.integers(1, 6))
    d = draw(st.integers(1, 4))
    n = draw(st.integers(1, 12))
    unit = st.floats(-1.0, 1.0, allow_nan=False)
    means = np.array(draw(st.lists(unit, min_size=k * d, max_size=k * d))).reshape(k, d)
    stds = np.array(draw(st.lists(st.floats(0.05, 1.0), min_size=k * d, max_size=k * d))).reshape(k, d)
    weights = np.array(draw(st.lists(st.floats(0.01, 1.0), min_size=k, max_size=k)))
    # Points near the components and far from them (the logsumexp must stay finite and exact).
    coord = st.one_of(st.floats(-2.0, 2.0), st.floats(-60.0, 60.0))
    z = np.array(draw(st.lists(coord, min_size=n * d, max_size=n * d))).reshape(n, d)
    return means, stds, weights, z


@settings(max_examples=80, deadline=None)
@given(mixtures_and_points())
def test_log_prob_matches_torch_mixture(case: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> None:
    means, stds, weights, z = case
    pop = make_population(means, stds, weights)
    assert_allclose(pop.weights(), weights / weights.sum(), rtol=1e-12)
    with torch.inference_mode():
        expected = torch_mixture(pop).log_prob(torch.from_numpy(z)).numpy()
        expected_components = torch.distributions.Normal(
            torch.from_numpy(pop.means()), torch.from_numpy(pop.stds())
        ).log_prob(torch.from_numpy(z)[:, None, :]).sum(-1).numpy()
    got = pop.log_prob(z)
    assert got.dtype == np.float64 and got.shape == (len(z),)
    assert_allclose(got, expected, rtol=1e-9, atol=1e-12)
    comp = pop.component_log_prob(z)
    assert comp.dtype == np.float64 and comp.shape == (len(z), len(pop))
    assert_allclose(comp, expected_components, rtol=1e-9, atol=1e-12)
    # float32 input is accepted and widened.
    assert_allclose(pop.log_prob(z.astype(np.float32)), pop.log_prob(z.astype(np.float32).astype(np.float64)))


def test_log_prob_is_finite_and_exact_far_from_every_component() -> None:
    pop = make_population(np.array([[0.0], [1.0]]), np.array([[0.1], [0.1]]))
    z = np.array([[100.0], [-1e3]])
    got = pop.log_prob(z)
    with torch.inference_mode():
        expected = torch_mixture(pop).log_prob(torch.from_numpy(z)).numpy()
    assert np.isfinite(got).all()
    assert_allclose(got, expected, rtol=1e-12)


def test_log_prob_of_a_large_batch_matches_torch() -> None:
    # Large enough to take the multi-threaded path.
    rng = np.random.default_rng(0)
    means = rng.uniform(-1, 1, (20, 3))
    stds = rng.uniform(0.1, 0.5, (20, 3))
    pop = make_population(means, stds, rng.uniform(0.1, 1.0, 20))
    z = rng.uniform(-1.5, 1.5, (5000, 3))
    with torch.inference_mode():
        expected = torch_mixture(pop).log_prob(torch.from_numpy(z)).numpy()
    assert_allclose(pop.log_prob(z), expected, rtol=1e-9)
    assert pop.log_prob(np.zeros((0, 3))).shape == (0,)


def test_construction_and_properties() -> None:
    pop = Population(3, 20)
    assert (pop.dim, pop.max_size, pop.dedup_threshold, pop.min_weight_factor) == (3, 20, 0.1, 0.1)
    assert len(pop) == 0 and pop.next_id == 0
    assert pop.means().shape == (0, 3) and pop.stds().shape == (0, 3)
    assert pop.weights().shape == (0,) and pop.ids().dtype == np.int64
    pop = Population(2, 5, dedup_threshold=0.2, min_weight_factor=0.5)
    assert (pop.dedup_threshold, pop.min_weight_factor) == (0.2, 0.5)
    assert repr(pop) == "Population(dim=2, max_size=5, len=0, ids=[])"


def test_constructor_rejects_a_non_integer_dim() -> None:
    with pytest.raises(TypeError, match="dim: expected an int"):
        Population(2.5, 4)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"dim": 0, "max_size": 5}, "dim"),
        ({"dim": -1, "max_size": 5}, "dim"),
        ({"dim": 2, "max_size": 0}, "max_size"),
        ({"dim": 2, "max_size": 2**64}, "max_size"),
        ({"dim": 2, "max_size": 5, "dedup_threshold": -0.1}, "dedup_threshold"),
        ({"dim": 2, "max_size": 5, "dedup_threshold": float("nan")}, "dedup_threshold"),
        ({"dim": 2, "max_size": 5, "min_weight_factor": float("inf")}, "min_weight_factor"),
    ],
)
def test_constructor_rejects_bad_configuration(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Population(**kwargs)  # type: ignore[arg-type]


def test_add_returns_monotonic_ids_that_are_never_reused_and_resets_weights() -> None:
    pop = Population(2, 5)
    assert pop.add([0.0, 0.0], [0.3, 0.3]) == 0
    assert pop.add(np.array([0.5, 0.0]), np.array([0.2, 0.4])) == 1
    pop.set_weights([3.0, 1.0])
    assert_allclose(pop.weights(), [0.75, 0.25])
    assert pop.add((0.0, 0.5), (0.1, 0.1)) == 2
    assert_allclose(pop.weights(), [1 / 3] * 3)
    pop.remove(1)
    assert pop.ids().tolist() == [0, 2]
    assert_allclose(pop.means(), [[0.0, 0.0], [0.0, 0.5]])
    assert_allclose(pop.stds(), [[0.3, 0.3], [0.1, 0.1]])
    assert_allclose(pop.weights(), [0.5, 0.5])
    assert pop.add([0.5, 0.0], [0.3, 0.3]) == 3
    assert pop.next_id == 4
    assert repr(pop) == "Population(dim=2, max_size=5, len=3, ids=[0, 2, 3])"


def test_dedup_rejects_means_strictly_within_the_threshold() -> None:
    pop = Population(2, 10)
    pop.add([0.0, 0.0], [0.3, 0.3])
    assert pop.add([0.0999, 0.0], [0.3, 0.3]) is None
    assert pop.add([0.07, -0.07], [0.3, 0.3]) is None  # Euclidean ≈ 0.099, not per coordinate
    assert len(pop) == 1
    assert pop.add([0.1001, 0.0], [0.3, 0.3]) == 1
    assert pop.add([-0.075, 0.075], [0.3, 0.3]) == 2  # ≈ 0.106 from the first member
    # Exactly at the threshold is kept (the authors' test is `norm < 0.1`).
    pop2 = Population(1, 10, dedup_threshold=0.25)
    pop2.add([0.0], [0.3])
    assert pop2.add([0.25], [0.3]) == 1
    assert pop2.add([0.3], [0.3]) is None
    # A discarded duplicate leaves weights and ids untouched.
    pop2.set_weights([0.2, 0.8])
    assert pop2.add([0.01], [0.3]) is None
    assert_allclose(pop2.weights(), [0.2, 0.8])
    assert pop2.next_id == 2


def test_full_population_refuses_add_until_a_member_is_removed() -> None:
    pop = Population(1, 2)
    pop.add([0.0], [0.3])
    pop.add([0.5], [0.3])
    with pytest.raises(ValueError, match=r"population is full \(max_size=2\); remove a member first"):
        pop.add([-0.5], [0.3])
    # Fullness is reported even for what would be a duplicate.
    with pytest.raises(ValueError, match="full"):
        pop.add([0.0], [0.3])
    pop.remove(0)
    assert pop.add([-0.5], [0.3]) == 2


def test_remove_lowest_removes_the_minimum_and_breaks_ties_to_the_earliest() -> None:
    pop = Population(1, 10)
    for x in (0.0, 0.2, 0.4, 0.6):
        pop.add([x], [0.3])
    assert pop.remove_lowest(np.array([1.0, -2.0, 5.0, -2.0])) == 1
    assert pop.ids().tolist() == [0, 2, 3]
    assert pop.remove_lowest([0.5, 0.5, 0.5]) == 0
    assert pop.ids().tolist() == [2, 3]
    assert_allclose(pop.weights(), [0.5, 0.5])
    assert pop.remove_lowest([2.0, 1.0]) == 3
    assert pop.ids().tolist() == [2]


@settings(max_examples=80, deadline=None)
@given(
    scores=st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=20),
    max_size_extra=st.integers(0, 30),
    factor=st.floats(0.0, 2.0),
)
def test_weights_from_scores_follow_the_floored_softmax(scores: list[float], max_size_extra: int, factor: float) -> None:
    k = len(scores)
    max_size = k + max_size_extra
    pop = Population(1, max_size, dedup_threshold=0.0, min_weight_factor=factor)
    for i in range(k):
        pop.add([i / k], [0.3])
    pop.set_weights_from_scores(np.array(scores))
    s = np.array(scores)
    p = np.exp(s - s.max())
    p /= p.sum()
    p = np.maximum(p, factor / max_size)  # the configured max_size, not len(pop)
    p /= p.sum()
    assert_allclose(pop.weights(), p, rtol=1e-12, atol=1e-300)
    assert pop.weights().sum() == pytest.approx(1.0, abs=1e-12)


def test_weights_floor_is_exact_for_negligible_softmax_entries() -> None:
    pop = Population(1, 20)
    for x in (0.0, 0.5, -0.5):
        pop.add([x], [0.3])
    pop.set_weights_from_scores([0.0, -800.0, -900.0])
    floor = 0.1 / 20
    total = 1.0 + 2 * floor
    assert_allclose(pop.weights(), [1 / total, floor / total, floor / total], rtol=1e-15)


def test_set_weights_validates_and_renormalises() -> None:
    pop = Population(1, 5)
    pop.add([0.0], [0.3])
    pop.add([0.5], [0.3])
    pop.set_weights(np.array([0.0, 4.0]))
    assert pop.weights().tolist() == [0.0, 1.0]
    with pytest.raises(ValueError, match="weights"):
        pop.set_weights([1.0, -1.0])
    with pytest.raises(ValueError, match="weights"):
        pop.set_weights([0.0, 0.0])
    with pytest.raises(ValueError, match="weights"):
        pop.set_weights([1.0])


def test_sample_is_clamped_to_the_unit_box_by_default() -> None:
    pop = make_population(np.array([[0.9, -0.9], [0.0, 0.0]]), np.array([[0.5, 0.5], [0.8, 0.8]]))
    z = pop.sample(5000, 1)
    assert z.shape == (5000, 2) and z.dtype == np.float64
    assert z.min() == -1.0 and z.max() == 1.0
    wide = pop.sample(5000, 1, clamp=None)
    assert wide.min() < -1.0 and wide.max() > 1.0
    # The clamp is applied to the same draws.
    assert_allclose(np.clip(wide, -1.0, 1.0), z)
    assert_allclose(pop.sample(5000, 1, clamp=(-0.5, 0.25)), np.clip(wide, -0.5, 0.25))
    assert_allclose(pop.sample(5000, 1, clamp=[-0.5, 0.25]), np.clip(wide, -0.5, 0.25))


def test_sample_component_frequencies_match_the_weights() -> None:
    # Far-apart, narrow components so each sample can also be attributed by position.
    means = np.array([[-0.75, 0.0], [-0.25, 0.0], [0.25, 0.0], [0.75, 0.0]])
    pop = make_population(means, np.full((4, 2), 0.01), weights=np.array([0.1, 0.2, 0.3, 0.4]))
    n = 20_000
    z, comps = pop.sample_with_components(n, seed=123)
    assert comps.dtype == np.int64 and comps.shape == (n,)
    nearest = np.argmin(np.linalg.norm(z[:, None, :] - means[None], axis=-1), axis=1)
    assert (nearest == comps).all()
    observed = np.bincount(comps, minlength=4)
    result = stats.chisquare(observed, n * pop.weights())
    assert result.pvalue > 1e-3, (observed, result)
    assert_allclose(z, pop.sample(n, seed=123))


def test_sample_within_component_moments() -> None:
    means = np.array([[0.3, -0.2, 0.0], [-0.6, 0.5, 0.1]])
    stds = np.array([[0.1, 0.2, 0.3], [0.3, 0.05, 0.15]])
    pop = make_population(means, stds, weights=np.array([0.3, 0.7]))
    z, comps = pop.sample_with_components(60_000, seed=9, clamp=None)
    for j in range(2):
        zj = z[comps == j]
        se = stds[j] / np.sqrt(len(zj))
        assert (np.abs(zj.mean(0) - means[j]) < 5 * se).all()
        assert_allclose(zj.std(0), stds[j], rtol=0.03)


def test_same_seed_same_samples() -> None:
    pop = make_population(np.array([[0.0], [0.5]]), np.array([[0.3], [0.2]]))
    a = pop.sample(100, 7)
    assert_allclose(a, pop.sample(100, 7))
    assert not np.array_equal(a, pop.sample(100, 8))
    assert pop.sample(0, 7).shape == (0, 1)
    assert pop.sample(3, 2**64 - 1).shape == (3, 1)  # the whole u64 seed range is usable
    # A population rebuilt from its dict draws the same skills.
    assert_allclose(Population.from_dict(pop.to_dict()).sample(100, 7), a)


def test_entropy_of_one_component_matches_the_analytic_value() -> None:
    stds = np.array([0.3, 0.1, 0.5])
    pop = make_population(np.array([[0.2, -0.4, 0.0]]), stds[None])
    analytic = float(np.sum(0.5 * LOG_2PI_E + np.log(stds)))
    # The Monte-Carlo standard error is sqrt(d / 2 / n) ≈ 0.0027.
    assert pop.entropy(200_000, 0) == pytest.approx(analytic, abs=0.012)
    assert pop.entropy(1000, 3) == pop.entropy(1000, 3)


def test_entropy_of_a_mixture_matches_an_independent_numpy_estimate() -> None:
    means = np.array([[0.0, 0.0], [0.4, -0.3], [-0.5, 0.6]])
    stds = np.array([[0.3, 0.3], [0.1, 0.2], [0.25, 0.15]])
    weights = np.array([0.5, 0.2, 0.3])
    pop = make_population(means, stds, weights)
    rng = np.random.default_rng(2024)
    n = 200_000
    comps = rng.choice(3, size=n, p=weights)
    z = means[comps] + stds[comps] * rng.standard_normal((n, 2))
    comp_lp = -0.5 * (((z[:, None, :] - means) / stds) ** 2).sum(-1) - np.log(stds).sum(-1) - np.log(2 * np.pi)
    mix_lp = np.logaddexp.reduce(comp_lp + np.log(weights), axis=1)
    reference = -mix_lp.mean()
    se = mix_lp.std() / np.sqrt(n)
    ours = pop.entropy(n, 11)
    assert abs(ours - reference) < 5 * np.sqrt(2) * se, (ours, reference, se)
    # And our own log-density agrees with numpy's on numpy's samples.
    assert_allclose(pop.log_prob(z), mix_lp, rtol=1e-10, atol=1e-12)


def populated() -> Population:
    pop = Population(2, 6, dedup_threshold=0.15, min_weight_factor=0.2)
    pop.add([0.0, 0.0], [0.3, 0.3])
    pop.add([0.5, 0.1], [0.2, 0.35])
    pop.add([-0.4, 0.7], [0.12, 0.3])
    pop.add([0.9, -0.9], [0.5, 0.1])
    pop.remove(1)
    pop.set_weights_from_scores([0.7, -1.3, 2.1])
    return pop


def test_to_dict_from_dict_round_trip_through_json() -> None:
    pop = populated()
    d = pop.to_dict()
    assert d["format"] == "rsd.Population" and d["version"] == 2
    text = json.dumps(d)
    back = Population.from_dict(json.loads(text))
    for attr in ("dim", "max_size", "dedup_threshold", "min_weight_factor", "next_id"):
        assert getattr(back, attr) == getattr(pop, attr)
    assert back.ids().tolist() == [0, 2, 3]
    for f in ("means", "stds", "generator_means", "weights"):
        np.testing.assert_array_equal(getattr(back, f)(), getattr(pop, f)())
    z = np.random.default_rng(0).uniform(-1, 1, (50, 2))
    np.testing.assert_array_equal(back.log_prob(z), pop.log_prob(z))
    assert back.add([0.3, 0.3], [0.2, 0.2]) == 4 == pop.add([0.3, 0.3], [0.2, 0.2])
    # Every value is a plain Python type.
    assert all(type(x) is float for row in d["means"] for x in row)
    assert all(type(x) is int for x in d["ids"])


def test_each_member_keeps_its_generator_mean() -> None:
    pop = Population(2, 4)
    assert pop.add([0.0, 0.0], [0.3, 0.3], generator_mean=[0.001, -0.002]) == 0
    assert pop.add([0.5, 0.1], [0.2, 0.3], generator_mean=np.arctanh([0.5, 0.1])) == 1
    assert pop.add([-0.4, 0.7], [0.1, 0.3]) == 2  # without one: its component mean
    assert pop.add([0.0, 0.01], [0.3, 0.3], generator_mean=[5.0, 5.0]) is None  # a near duplicate
    np.testing.assert_array_equal(pop.generator_means(), [[0.001, -0.002], np.arctanh([0.5, 0.1]), [-0.4, 0.7]])
    pop.remove_lowest([1.0, -1.0, 0.0])
    np.testing.assert_array_equal(pop.generator_means(), [[0.001, -0.002], [-0.4, 0.7]])
    back = Population.from_dict(json.loads(json.dumps(pop.to_dict())))
    np.testing.assert_array_equal(back.generator_means(), pop.generator_means())
    with pytest.raises(ValueError, match="generator_mean"):
        pop.add([0.9, 0.9], [0.1, 0.1], generator_mean=[1.0])
    with pytest.raises(ValueError, match="generator_mean"):
        pop.add([0.9, 0.9], [0.1, 0.1], generator_mean=[1.0, float("nan")])
    assert len(pop) == 2


def test_a_version_1_snapshot_reads_with_the_component_means_as_generator_means() -> None:
    d = populated().to_dict()
    del d["generator_means"]
    d["version"] = 1
    back = Population.from_dict(d)
    np.testing.assert_array_equal(back.generator_means(), back.means())
    assert back.to_dict()["version"] == 2


def test_empty_population_round_trips_and_keeps_its_id_counter() -> None:
    pop = Population(3, 4)
    pop.add([0.0, 0.0, 0.0], [0.3, 0.3, 0.3])
    pop.remove(0)
    back = Population.from_dict(json.loads(json.dumps(pop.to_dict())))
    assert len(back) == 0 and back.next_id == 1 and back.means().shape == (0, 3)


def test_pickle_and_deepcopy() -> None:
    pop = populated()
    for clone in (pickle.loads(pickle.dumps(pop)), copy.deepcopy(pop)):
        assert isinstance(clone, Population)
        assert clone.ids().tolist() == pop.ids().tolist()
        np.testing.assert_array_equal(clone.weights(), pop.weights())
    clone = copy.deepcopy(pop)
    clone.remove(0)
    assert len(pop) == 3


def corrupt(change: dict[str, object] | None = None, drop: str | None = None) -> dict[str, object]:
    d = populated().to_dict()
    if drop is not None:
        del d[drop]
    d.update(change or {})
    return d


@pytest.mark.parametrize(
    ("d", "match"),
    [
        (corrupt(drop="means"), "missing key 'means'"),
        (corrupt(drop="next_id"), "missing key 'next_id'"),
        (corrupt(drop="format"), "missing key 'format'"),
        (corrupt({"version": 3}), "version"),
        (corrupt({"version": 0}), "version"),
        (corrupt({"version": 1}), "generator_means: not part of a version-1 snapshot"),
        (corrupt(drop="generator_means"), "missing key 'generator_means'"),
        (corrupt({"generator_means": [[0.0, 0.0]]}), "generator_means: expected 3 rows"),
        (corrupt({"generator_means": [[0.0, float("inf")], [0.1, 0.1], [0.2, 0.2]]}), "generator_means"),
        (corrupt({"version": "1"}), "version"),
        (corrupt({"format": "rsd.SeenBuffer"}), "format"),
        (corrupt({"extra": 1}), "unknown key 'extra'"),
        (corrupt({"means": [[0.0, 0.0], [0.1, 0.1]]}), "means: expected 3 rows"),
        (corrupt({"stds": [[0.3, 0.3], [0.3], [0.3, 0.3]]}), "stds: row 1 has 1 values, expected dim=2"),
        (corrupt({"means": "abc"}), "means"),
        (corrupt({"weights": [0.5, 0.5]}), "weights"),
        (corrupt({"weights": [0.5, 0.6, 0.1]}), "weights: must sum to 1"),
        (corrupt({"weights": [1.5, -0.6, 0.1]}), "weights"),
        (corrupt({"stds": [[0.3, 0.3], [0.0, 0.3], [0.3, 0.3]]}), "stds"),
        (corrupt({"means": [[0.0, float("nan")], [0.1, 0.1], [0.2, 0.2]]}), "means"),
        (corrupt({"ids": [0, 2, 2]}), "ids: id 2 appears more than once"),
        (corrupt({"ids": [0, -2, 3]}), "ids"),
        (corrupt({"next_id": 3}), "next_id"),
        (corrupt({"max_size": 2}), "max_size"),
        (corrupt({"dim": 3}), "means: row 0 has 2 values, expected dim=3"),
        (corrupt({"dim": 0}), "dim"),
        (corrupt({"dedup_threshold": "x"}), "dedup_threshold"),
        (corrupt({"min_weight_factor": -1.0}), "min_weight_factor"),
    ],
)
def test_from_dict_refuses_corrupted_dicts(d: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Population.from_dict(d)


def test_from_dict_requires_a_dict() -> None:
    with pytest.raises(TypeError, match="d: expected a dict"):
        Population.from_dict([("format", "rsd.Population")])  # type: ignore[arg-type]


def one_member() -> Population:
    pop = Population(2, 4)
    pop.add([0.0, 0.0], [0.3, 0.3])
    return pop


@pytest.mark.parametrize(
    ("call", "exc", "match"),
    [
        (lambda p: p.add(np.array(["a", "b"]), [0.3, 0.3]), TypeError, "mean"),
        (lambda p: p.add("ab", [0.3, 0.3]), TypeError, "mean"),
        (lambda p: p.add([0.5, 0.5], np.array([True, True])), TypeError, "std"),
        (lambda p: p.add([0.5], [0.3, 0.3]), ValueError, "mean: expected 2 values"),
        (lambda p: p.add(np.zeros((2, 1)), [0.3, 0.3]), ValueError, "mean"),
        (lambda p: p.add([0.5, 0.5], [0.3, 0.3, 0.3]), ValueError, "std"),
        (lambda p: p.add([np.nan, 0.5], [0.3, 0.3]), ValueError, "mean"),
        (lambda p: p.add([0.5, 0.5], [0.3, 0.0]), ValueError, "std"),
        (lambda p: p.add([0.5, 0.5], [-0.3, 0.3]), ValueError, "std"),
        (lambda p: p.add([0.5, 0.5], [np.inf, 0.3]), ValueError, "std"),
        (lambda p: p.remove(5), ValueError, "id"),
        (lambda p: p.remove(-1), ValueError, "id"),
        (lambda p: p.remove_lowest([1.0, 2.0]), ValueError, "scores: expected 1 values"),
        (lambda p: p.remove_lowest([np.nan]), ValueError, "scores"),
        (lambda p: p.set_weights_from_scores([np.inf]), ValueError, "scores"),
        (lambda p: p.set_weights_from_scores("a"), TypeError, "scores"),
        (lambda p: p.log_prob([[0.0, 0.0]]), TypeError, "z"),
        (lambda p: p.log_prob(np.zeros((3, 2), dtype=np.int64)), TypeError, "z"),
        (lambda p: p.log_prob(np.zeros((3, 3))), ValueError, r"z: expected a float array of shape \[N, 2\]"),
        (lambda p: p.log_prob(np.zeros(2)), ValueError, "z"),
        (lambda p: p.log_prob(np.array([[0.0, np.nan]])), ValueError, "z"),
        (lambda p: p.component_log_prob(np.zeros((3, 1))), ValueError, "z"),
        (lambda p: p.sample(-1, 0), ValueError, r"n: must be an integer in \[0, 2\*\*64\), got -1"),
        (lambda p: p.sample(4, -3), ValueError, "seed"),
        (lambda p: p.sample(4, 2**64), ValueError, "seed"),
        (lambda p: p.sample(4, 1.5), TypeError, "seed: expected an int"),
        (lambda p: p.sample(4.0, 1), TypeError, "n: expected an int"),
        (lambda p: p.sample(2**70, 0), ValueError, "n"),
        (lambda p: p.sample(2**62, 0), ValueError, "n: cannot allocate"),
        (lambda p: p.sample(4, 0, clamp=(1.0, -1.0)), ValueError, "clamp"),
        (lambda p: p.sample(4, 0, clamp=(0.0, np.nan)), ValueError, "clamp"),
        (lambda p: p.sample(4, 0, clamp=(0.0,)), ValueError, "clamp"),
        (lambda p: p.sample(4, 0, clamp="ab"), TypeError, "clamp: expected None or a"),
        (lambda p: p.sample(4, 0, clamp=(0.0, 1.0, 2.0)), ValueError, "clamp: expected None or a"),
        (lambda p: p.sample_with_components(4, 0, clamp=1.0), TypeError, "clamp"),
        (lambda p: p.entropy(0, 0), ValueError, "n_samples"),
        (lambda p: p.entropy(-5, 0), ValueError, "n_samples"),
        (lambda p: p.entropy(10, -1), ValueError, "seed"),
    ],
)
def test_bad_input_is_refused_with_the_argument_named(call, exc: type[Exception], match: str) -> None:  # type: ignore[no-untyped-def]
    pop = one_member()
    before = pop.to_dict()
    with pytest.raises(exc, match=match):
        call(pop)
    assert pop.to_dict() == before


@pytest.mark.parametrize(
    "call",
    [
        lambda p: p.log_prob(np.zeros((1, 2))),
        lambda p: p.component_log_prob(np.zeros((1, 2))),
        lambda p: p.sample(3, 0),
        lambda p: p.sample_with_components(3, 0),
        lambda p: p.entropy(10, 0),
        lambda p: p.set_weights_from_scores([]),
        lambda p: p.set_weights([]),
        lambda p: p.remove_lowest([]),
    ],
)
def test_empty_population_operations_say_it_is_empty(call) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="empty"):
        call(Population(2, 4))


def test_uniform_entropy_is_a_read_only_query():
    """The entropy of the equal-weight mixture, without changing the weights the next draw uses."""
    p = Population(2, 5, 0.1, 0.1)
    p.add([0.0, 0.0], [0.2, 0.2])
    p.add([0.8, -0.5], [0.1, 0.3])
    p.set_weights([3.0, 1.0])
    measured = p.uniform_entropy(2_000, 4)
    assert p.weights().tolist() == [0.75, 0.25]
    p.set_weights([1.0, 1.0])
    assert measured == p.entropy(2_000, 4)
    with pytest.raises(ValueError):
        p.uniform_entropy(0, 4)
    with pytest.raises(ValueError):
        Population(2, 5, 0.1, 0.1).uniform_entropy(10, 0)
