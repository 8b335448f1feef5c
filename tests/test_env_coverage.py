"""Coverage ceilings (docs/reference.md §8.1): every reachable unit cell of the maze, counted by CoverageGrid."""

import numpy as np
import pytest

from rsd._core import CoverageGrid
from rsd.envs.maze import maze_geometry

# (env, agent radius: ball 0.1 / ant torso 0.25, expected unit cells)
CEILINGS = [("pointmaze-large", 0.1, 88), ("antmaze-large", 0.25, 736), ("antmaze-medium", 0.25, 26 * 16)]


@pytest.mark.parametrize(("name", "radius", "cells"), CEILINGS)
def test_coverage_ceiling(name, radius, cells):
    points = maze_geometry(name).free_points(margin=radius, spacing=0.05)
    grid = CoverageGrid(bin_size=1.0)
    grid.add(points)
    assert grid.count() == cells
    # Same count from numpy, so the geometry and the grid agree independently.
    assert len(np.unique(np.floor(points).astype(np.int64), axis=0)) == cells


def test_ceiling_is_a_ceiling_for_real_motion():
    """Random point-maze motion never marks a cell outside the ceiling's set."""
    from rsd.envs import make_env

    geometry = maze_geometry("pointmaze-large")
    reachable = CoverageGrid(bin_size=1.0)
    reachable.add(geometry.free_points(margin=0.1, spacing=0.05))
    allowed = {tuple(c) for c in reachable.cells()}
    env = make_env("pointmaze-large", seed=0, max_episode_steps=2000)
    env.reset()
    rng = np.random.default_rng(0)
    xy = []
    action = np.zeros(2, dtype=np.float32)
    for t in range(2000):
        if t % 50 == 0:
            action = rng.uniform(-1, 1, 2).astype(np.float32)
        xy.append(env.step(action)[4]["xy"])
    visited = CoverageGrid(bin_size=1.0)
    visited.add(np.stack(xy))
    assert {tuple(c) for c in visited.cells()} <= allowed
    assert visited.count() > 4
