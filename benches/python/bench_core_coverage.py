"""CoverageGrid from Python vs numpy, in the same run.

    python benches/python/bench_core_coverage.py
"""

from __future__ import annotations

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import median_us, print_table, row  # noqa: E402

from rsd._core import CoverageGrid  # noqa: E402


def trajectories(n_traj: int = 100, steps: int = 300, seed: int = 0) -> np.ndarray:
    """Random walks in a 40 × 40 box: 100 × 300 points, like the authors' evaluation."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(0, 40, size=(n_traj, 1, 2))
    walk = np.cumsum(rng.normal(0, 0.3, size=(n_traj, steps, 2)), axis=1)
    return np.clip(start + walk, 0, 40).reshape(-1, 2)


def run() -> list[dict]:
    xy = trajectories()
    assert CoverageGrid().add(xy) == len(np.unique(np.floor(xy), axis=0))

    def ours():
        g = CoverageGrid(1.0)
        g.add(xy)
        return g.count()

    def numpy_unique_axis0():
        return len(np.unique(np.floor(xy), axis=0))

    def numpy_unique_packed():
        cells = np.floor(xy).astype(np.int64)
        return len(np.unique(cells[:, 0] * (1 << 32) + cells[:, 1]))

    t = median_us(ours)
    return [
        row("coverage of 30,000 points", t, median_us(numpy_unique_axis0), "np.unique(floor(xy), axis=0)"),
        row("coverage of 30,000 points", t, median_us(numpy_unique_packed), "np.unique on packed int64 keys"),
    ]


if __name__ == "__main__":
    print_table(run())
