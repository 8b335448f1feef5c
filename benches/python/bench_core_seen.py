"""SeenBuffer from Python, against what one would write without it (same process, same data).

* 16 `argmax_log_prob` queries over 1e5 points, d = 4, vs numpy brute force as one matrix product
  (Σ w x² − 2 Σ w m x + Σ w m² with w = 1/s², then argmin): with the tree already built, and
  including the rebuild that the first query after an `extend` pays.
* 16 `nearest` queries vs `scipy.spatial.cKDTree`: query only, and build + query.

Times are medians over repeats (`time.perf_counter`), in microseconds; `ratio` = ref_us / ours_us
(> 1: ours is faster). Build with `maturin develop --release` first.

    python benches/python/bench_core_seen.py [--repeats 200]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree  # type: ignore[import-untyped, unused-ignore]

from rsd._core import SeenBuffer

N, DIM, M = 100_000, 4, 16
BRUTE = "numpy matmul brute force"


def median_us(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of `fn` in µs."""
    fn()  # warm-up: page in, first-call costs
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def stacked_points(points: np.ndarray) -> np.ndarray:
    """[x², x]: the per-point half of the expanded weighted distance, shape [N, 2d]."""
    return np.concatenate([points**2, points], axis=1)


def numpy_argmax_log_prob(stacked: np.ndarray, means: np.ndarray, stds: np.ndarray) -> np.ndarray:
    """argmin_j Σ_a w_a (x_ja − m_a)² for each Gaussian, as one [M, 2d] @ [2d, N] product."""
    w = 1.0 / stds**2
    per_query = np.concatenate([w, -2.0 * w * means], axis=1)
    sq = per_query @ stacked.T + (w * means**2).sum(axis=1, keepdims=True)
    nearest: np.ndarray = sq.argmin(axis=1)
    return nearest


def row(op: str, ours_us: float, ref_us: float, ref: str) -> dict[str, object]:
    return {"op": op, "ours_us": ours_us, "ref_us": ref_us, "ref": ref, "ratio": ref_us / ours_us}


def run(repeats: int = 200) -> list[dict[str, object]]:
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (N, DIM))
    means = rng.uniform(-1, 1, (M, DIM))
    stds = rng.uniform(0.1, 0.5, (M, DIM))
    fresh = rng.uniform(-1, 1, (M, DIM))  # what an epoch appends (one final state per skill)
    slow_repeats = max(5, repeats // 10)

    buf = SeenBuffer(DIM)
    buf.extend(points)
    stacked = stacked_points(points)
    # Both sides must agree before their times mean anything.
    expected = numpy_argmax_log_prob(stacked, means, stds)
    assert np.array_equal(buf.argmax_log_prob(means, stds), expected)
    tree = cKDTree(points)
    assert np.array_equal(buf.nearest(means)[0], tree.query(means, k=1)[1])

    rows = []
    ours = median_us(lambda: buf.argmax_log_prob(means, stds), repeats)
    ref = median_us(lambda: numpy_argmax_log_prob(stacked, means, stds), slow_repeats)
    rows.append(row("argmax_log_prob 16q N=1e5 d=4 (tree built)", ours, ref, BRUTE))

    grown = [points]

    def extend_and_query() -> object:
        buf.extend(fresh)
        return buf.argmax_log_prob(means, stds)

    def numpy_extend_and_query() -> object:
        grown.append(fresh)
        return numpy_argmax_log_prob(stacked_points(np.concatenate(grown)), means, stds)

    ours = median_us(extend_and_query, slow_repeats)
    ref = median_us(numpy_extend_and_query, slow_repeats)
    op = "argmax_log_prob 16q N=1e5 d=4 (incl. rebuild after extend)"
    rows.append(row(op, ours, ref, BRUTE))

    ours = median_us(lambda: buf.nearest(means), repeats)
    ref = median_us(lambda: tree.query(means, k=1), repeats)
    rows.append(row("nearest 16q N=1e5 d=4 (query only)", ours, ref, "scipy cKDTree.query"))

    def build_and_query() -> object:
        fresh_buf = SeenBuffer(DIM)
        fresh_buf.extend(points)
        return fresh_buf.nearest(means)

    ours = median_us(build_and_query, slow_repeats)
    ref = median_us(lambda: cKDTree(points).query(means, k=1), slow_repeats)
    op = "nearest 16q N=1e5 d=4 (build + query)"
    rows.append(row(op, ours, ref, "scipy cKDTree build+query"))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    rows = run(args.repeats)
    print(f"{'op':62s} {'ours_us':>10s} {'ref_us':>10s} {'ratio':>8s}  ref")
    for r in rows:
        print(
            f"{r['op']:62s} {r['ours_us']:10.1f} {r['ref_us']:10.1f} {r['ratio']:8.1f}  {r['ref']}"
        )


if __name__ == "__main__":
    main()
