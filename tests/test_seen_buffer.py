"""`rsd._core.SeenBuffer`: exact KD-tree queries checked against numpy brute force."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rsd._core import SeenBuffer

PROPERTY = settings(max_examples=60, deadline=None)

# Values are compared with rtol=1e-12; the tiny atol only covers log-densities that cancel to ~0,
# where the relative error of two ~1e2-sized terms is not meaningful.
RTOL, ATOL = 1e-12, 1e-12


def brute_nearest(points: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    sq = ((points[None, :, :] - queries[:, None, :]) ** 2).sum(-1)
    idx = sq.argmin(axis=1)
    return idx, np.sqrt(sq[np.arange(len(queries)), idx])


def brute_log_prob(points: np.ndarray, means: np.ndarray, stds: np.ndarray) -> np.ndarray:
    """log N(x_j; m_i, s_i) for every (Gaussian i, point j): shape [M, N]."""
    d = points.shape[1]
    quad = (((points[None, :, :] - means[:, None, :]) / stds[:, None, :]) ** 2).sum(-1)
    norm = np.log(stds).sum(-1)[:, None] + 0.5 * d * math.log(2 * math.pi)
    log_prob: np.ndarray = -0.5 * quad - norm
    return log_prob


def brute_chunked(lp: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per (Gaussian, chunk) argmax (global index) and max over the first (N // k) * k points."""
    m, n = lp.shape
    size = n // k
    chunked = lp[:, : size * k].reshape(m, k, size)
    local = chunked.argmax(axis=-1)
    return local + size * np.arange(k)[None, :], chunked.max(axis=-1)


@st.composite
def cases(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous random points, means and stds (so index ties have probability ~0)."""
    dim = draw(st.sampled_from([1, 2, 3, 4, 6, 8]))
    n = draw(st.integers(1, 2500))
    m = draw(st.integers(0, 20))
    dtype = draw(st.sampled_from([np.float32, np.float64]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    points = rng.uniform(-1, 1, (n, dim)).astype(dtype)
    means = rng.uniform(-1.5, 1.5, (m, dim)).astype(dtype)
    stds = rng.uniform(0.05, 0.6, (m, dim)).astype(dtype)
    return points, means, stds


def filled(points: np.ndarray) -> SeenBuffer:
    buf = SeenBuffer(points.shape[1])
    buf.extend(points)
    return buf


@PROPERTY
@given(cases())
def test_nearest_matches_brute_force(case: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    points, queries, _ = case
    idx, dist = filled(points).nearest(queries)
    ref_idx, ref_dist = brute_nearest(points.astype(np.float64), queries.astype(np.float64))
    assert idx.dtype == np.int64 and idx.shape == (len(queries),)
    assert dist.dtype == np.float64 and dist.shape == (len(queries),)
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_allclose(dist, ref_dist, rtol=RTOL, atol=ATOL)


@PROPERTY
@given(cases())
def test_log_prob_maximum_matches_brute_force(
    case: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    points, means, stds = case
    buf = filled(points)
    lp = brute_log_prob(*(a.astype(np.float64) for a in (points, means, stds)))
    idx = buf.argmax_log_prob(means, stds)
    best = buf.max_log_prob(means, stds)
    assert idx.dtype == np.int64 and idx.shape == (len(means),)
    assert best.dtype == np.float64 and best.shape == (len(means),)
    np.testing.assert_array_equal(idx, lp.argmax(axis=1))
    np.testing.assert_allclose(best, lp.max(axis=1), rtol=RTOL, atol=ATOL)


@PROPERTY
@given(cases(), st.data())
def test_chunked_maximum_matches_brute_force(
    case: tuple[np.ndarray, np.ndarray, np.ndarray], data: st.DataObject
) -> None:
    points, means, stds = case
    k = data.draw(st.integers(1, min(len(points), 40)), label="chunks")
    buf = filled(points)
    lp = brute_log_prob(*(a.astype(np.float64) for a in (points, means, stds)))
    ref_idx, ref_best = brute_chunked(lp, k)
    idx = buf.argmax_log_prob(means, stds, chunks=k)
    best = buf.max_log_prob(means, stds, chunks=k)
    assert idx.shape == (len(means), k) and idx.dtype == np.int64
    assert best.shape == (len(means), k) and best.dtype == np.float64
    np.testing.assert_array_equal(idx, ref_idx)
    np.testing.assert_allclose(best, ref_best, rtol=RTOL, atol=ATOL)


def test_chunks_reproduce_the_authors_reshape_and_review() -> None:
    """docs/reference.md §7.3: reshape to [N/B, B, d], log q -> [N/B, B], re-view (not transpose) as [B, N/B],
    max over the last axis."""
    rng = np.random.default_rng(0)
    b, d = 16, 4
    # The remainder (5 points) is truncated, as in the authors' code.
    points = rng.uniform(-1, 1, (16 * 7 + 5, d))
    mean, std = rng.uniform(-1, 1, d), rng.uniform(0.1, 0.5, d)
    n_use = len(points) // b * b
    x = points[:n_use].reshape(n_use // b, b, d)
    logq = (-0.5 * ((x - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)
    authors = logq.reshape(b, n_use // b).max(axis=-1)
    ours = filled(points).max_log_prob(mean[None, :], std[None, :], chunks=b)
    np.testing.assert_allclose(ours[0], authors, rtol=RTOL, atol=ATOL)


def test_exact_ties_return_the_first_occurrence_like_numpy() -> None:
    # Small integers and power-of-two stds: every distance is exact, so ties are exact in both.
    rng = np.random.default_rng(1)
    for dim in (1, 2, 4):
        points = rng.integers(0, 3, (2000, dim)).astype(np.float64)
        queries = rng.integers(0, 3, (50, dim)) - 0.5
        stds = np.where(rng.random((50, dim)) < 0.5, 0.5, 1.0)
        buf = filled(points)
        idx, _ = buf.nearest(queries)
        np.testing.assert_array_equal(idx, brute_nearest(points, queries)[0])
        lp = brute_log_prob(points, queries, stds)
        np.testing.assert_array_equal(buf.argmax_log_prob(queries, stds), lp.argmax(axis=1))
        ref_idx, _ = brute_chunked(lp, 7)
        np.testing.assert_array_equal(buf.argmax_log_prob(queries, stds, chunks=7), ref_idx)


def test_extend_after_query_rebuilds_the_tree() -> None:
    rng = np.random.default_rng(2)
    first = rng.uniform(-1, 1, (5000, 4))
    queries = rng.uniform(-1, 1, (30, 4))
    stds = rng.uniform(0.1, 0.5, (30, 4))
    buf = filled(first)
    buf.nearest(queries)
    buf.argmax_log_prob(queries, stds, chunks=16)
    second = queries + 1e-9  # each query gets a point practically on top of it
    buf.extend(second)
    everything = np.concatenate([first, second])
    idx, dist = buf.nearest(queries)
    np.testing.assert_array_equal(idx, np.arange(5000, 5030))
    np.testing.assert_allclose(dist, brute_nearest(everything, queries)[1], rtol=RTOL)
    lp = brute_log_prob(everything, queries, stds)
    np.testing.assert_array_equal(buf.argmax_log_prob(queries, stds), lp.argmax(axis=1))
    np.testing.assert_array_equal(
        buf.argmax_log_prob(queries, stds, chunks=16), brute_chunked(lp, 16)[0]
    )
    buf.extend(np.empty((0, 4)))
    assert len(buf) == 5030
    np.testing.assert_array_equal(buf.points(), everything)


def test_clear_empties_and_the_buffer_is_reusable() -> None:
    rng = np.random.default_rng(3)
    buf = filled(rng.uniform(-1, 1, (100, 2)))
    buf.nearest(np.zeros((1, 2)))
    buf.clear()
    assert len(buf) == 0
    assert buf.points().shape == (0, 2)
    with pytest.raises(ValueError, match="empty"):
        buf.nearest(np.zeros((1, 2)))
    fresh = rng.uniform(-1, 1, (10, 2))
    buf.extend(fresh)
    idx, _ = buf.nearest(fresh)
    np.testing.assert_array_equal(idx, np.arange(10))


def test_points_is_a_float64_copy_and_repr_dim_len() -> None:
    points = np.arange(12, dtype=np.float32).reshape(6, 2)
    buf = filled(points)
    out = buf.points()
    assert out.dtype == np.float64 and out.shape == (6, 2)
    np.testing.assert_array_equal(out, points)
    out[0, 0] = 99.0
    assert buf.points()[0, 0] == 0.0
    assert buf.dim == 2 and len(buf) == 6
    assert repr(buf) == "SeenBuffer(dim=2, len=6)"


def test_non_contiguous_input_is_read_correctly() -> None:
    rng = np.random.default_rng(4)
    wide = rng.uniform(-1, 1, (200, 6))
    points = wide[:, ::2]  # a strided view
    buf = filled(points)
    np.testing.assert_array_equal(buf.points(), points)
    queries = wide[:20, 1::2]
    np.testing.assert_array_equal(buf.nearest(queries)[0], brute_nearest(points, queries)[0])


def test_no_queries_give_empty_results() -> None:
    buf = filled(np.zeros((3, 2)))
    idx, dist = buf.nearest(np.empty((0, 2)))
    assert idx.shape == (0,) and dist.shape == (0,)
    assert buf.argmax_log_prob(np.empty((0, 2)), np.empty((0, 2))).shape == (0,)
    assert buf.max_log_prob(np.empty((0, 2)), np.empty((0, 2)), chunks=3).shape == (0, 3)


GOOD = np.zeros((2, 3))
ONES = np.ones((2, 3))


@pytest.mark.parametrize(
    ("call", "error", "name"),
    [
        (lambda b: b.extend([[0.0, 0.0, 0.0]]), TypeError, "points"),
        (lambda b: b.extend(np.zeros((2, 3), dtype=np.int64)), TypeError, "points"),
        (lambda b: b.extend(np.zeros((2, 2))), ValueError, "points"),
        (lambda b: b.extend(np.zeros(3)), ValueError, "points"),
        (lambda b: b.extend(np.array([[0.0, np.nan, 0.0]])), ValueError, "points"),
        (lambda b: b.extend(np.array([[0.0, np.inf, 0.0]])), ValueError, "points"),
        (lambda b: b.nearest([[0.0, 0.0, 0.0]]), TypeError, "queries"),
        (lambda b: b.nearest(np.zeros((2, 3), dtype=np.int32)), TypeError, "queries"),
        (lambda b: b.nearest(np.zeros((2, 4))), ValueError, "queries"),
        (lambda b: b.nearest(np.full((1, 3), np.nan)), ValueError, "queries"),
        (lambda b: b.argmax_log_prob(GOOD.tolist(), ONES), TypeError, "means"),
        (lambda b: b.argmax_log_prob(GOOD, ONES.astype(np.int64)), TypeError, "stds"),
        (lambda b: b.argmax_log_prob(np.zeros((2, 2)), ONES), ValueError, "means"),
        (lambda b: b.argmax_log_prob(GOOD, np.ones((3, 3))), ValueError, "stds"),
        (lambda b: b.argmax_log_prob(GOOD, np.ones((2, 2))), ValueError, "stds"),
        (lambda b: b.max_log_prob(GOOD, np.ones(3)), ValueError, "stds"),
        (lambda b: b.argmax_log_prob(GOOD, np.zeros((2, 3))), ValueError, "stds"),
        (lambda b: b.max_log_prob(GOOD, -ONES), ValueError, "stds"),
        (lambda b: b.max_log_prob(GOOD, np.full((2, 3), np.inf)), ValueError, "stds"),
        (lambda b: b.argmax_log_prob(np.full((2, 3), np.inf), ONES), ValueError, "means"),
        (lambda b: b.argmax_log_prob(GOOD, ONES, chunks=0), ValueError, "chunks"),
        (lambda b: b.argmax_log_prob(GOOD, ONES, chunks=-2), ValueError, "chunks"),
        (lambda b: b.max_log_prob(GOOD, ONES, chunks=5), ValueError, "chunks"),
    ],
)
def test_bad_input_raises_naming_the_argument(
    call: Callable[[SeenBuffer], object], error: type[Exception], name: str
) -> None:
    buf = filled(np.zeros((4, 3)))
    with pytest.raises(error, match=name):
        call(buf)
    assert len(buf) == 4  # a rejected extend leaves the buffer unchanged


@pytest.mark.parametrize("dim", [0, -1])
def test_dim_must_be_positive(dim: int) -> None:
    with pytest.raises(ValueError, match="dim"):
        SeenBuffer(dim)


@pytest.mark.parametrize(
    "call",
    [
        lambda b: b.nearest(np.zeros((1, 2))),
        lambda b: b.argmax_log_prob(np.zeros((1, 2)), np.ones((1, 2))),
        lambda b: b.max_log_prob(np.zeros((1, 2)), np.ones((1, 2)), chunks=1),
    ],
)
def test_querying_an_empty_buffer_raises(call: Callable[[SeenBuffer], object]) -> None:
    with pytest.raises(ValueError, match="empty"):
        call(SeenBuffer(2))
