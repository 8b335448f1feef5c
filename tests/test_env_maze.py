"""Maze geometry in the D4RL frame, the drawing helper and the zero-shot goal list (docs/reference.md §8.2, §15.9)."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from rsd.envs import (  # noqa: E402
    antmaze_to_pointmaze,
    draw,
    maze_geometry,
    pointmaze_to_antmaze,
    zero_shot_goals,
)

MAZES = ["pointmaze-large", "antmaze-medium", "antmaze-large"]
FREE = {"pointmaze-large": 46, "antmaze-medium": 26, "antmaze-large": 46}


@pytest.mark.parametrize("name", MAZES)
def test_cell_counts_and_start(name):
    g = maze_geometry(name)
    assert len(g.free_cells) == FREE[name]
    assert len(g.free_cells) + len(g.wall_cells) == g.shape[0] * g.shape[1]
    assert not g.is_wall(*g.start_cell) and not g.is_wall(*g.goal_cell)


def test_d4rl_cell_centres():
    np.testing.assert_allclose(maze_geometry("antmaze-large").cell_centre(7, 9), [32.0, 24.0])
    np.testing.assert_allclose(maze_geometry("antmaze-large").cell_centre(1, 1), [0.0, 0.0])
    np.testing.assert_allclose(maze_geometry("pointmaze-large").cell_centre(7, 9), [6.8, 8.8])
    np.testing.assert_allclose(maze_geometry("pointmaze-large").cell_centre(1, 1), [0.8, 0.8])


@pytest.mark.parametrize("name", MAZES)
def test_walls_and_free_cells_tile_the_map(name):
    g = maze_geometry(name)
    area = lambda r: float(np.sum((r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])))  # noqa: E731
    x0, x1, y0, y1 = g.extent
    assert area(g.walls) + area(g.free_rectangles) == pytest.approx((x1 - x0) * (y1 - y0))
    assert not g.in_wall(g.cell_centres(g.free_cells)).any()
    assert g.in_wall(g.cell_centres(g.wall_cells)).all()
    assert g.in_wall([[x0 - 1.0, y0 - 1.0]]).all()  # outside the map counts as wall


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(MAZES), st.floats(-0.49, 0.49), st.floats(-0.49, 0.49), st.integers(0, 200))
def test_cells_of_inverts_cell_centres(name, du, dv, k):
    g = maze_geometry(name)
    rows, cols = g.shape
    i, j = k % rows, (k // rows) % cols
    point = g.cell_centre(i, j) + g.cell_size * np.array([du, dv])
    np.testing.assert_array_equal(g.cells_of(point)[0], [i, j])


@settings(max_examples=60, deadline=None)
@given(st.floats(-5, 15), st.floats(-5, 15))
def test_pointmaze_antmaze_conversion_round_trips(q0, q1):
    q = np.array([q0, q1])
    np.testing.assert_allclose(antmaze_to_pointmaze(pointmaze_to_antmaze(q)), q, atol=1e-12)


def test_pointmaze_cells_convert_to_antmaze_cells():
    point, ant = maze_geometry("pointmaze-large"), maze_geometry("antmaze-large")
    np.testing.assert_allclose(pointmaze_to_antmaze(point.cell_centres(point.free_cells)),
                               ant.cell_centres(ant.free_cells), atol=1e-12)


@pytest.mark.parametrize("name", MAZES)
def test_goal_list(name):
    g = maze_geometry(name)
    goals = zero_shot_goals(name, seed=0)
    assert goals.shape == (FREE[name], 2)
    # One goal per free cell, in that cell, row-major.
    np.testing.assert_array_equal(g.cells_of(goals), g.free_cells)
    offset = goals - g.cell_centres(g.free_cells)
    high = 1.0 if g.cell_size == 4.0 else 0.25  # U(0, 1)² antmaze units = U(0, 0.25)² maze2d units
    assert np.all(offset >= 0) and np.all(offset <= high)
    np.testing.assert_array_equal(goals, zero_shot_goals(name, seed=0))
    assert not np.array_equal(goals, zero_shot_goals(name, seed=1))


def test_pointmaze_goals_are_the_converted_antmaze_large_goals():
    np.testing.assert_allclose(zero_shot_goals("pointmaze-large", seed=4),
                               antmaze_to_pointmaze(zero_shot_goals("antmaze-large", seed=4)))


@pytest.mark.parametrize("name", MAZES)
@pytest.mark.parametrize("antmaze_units", [False, True])
def test_draw_adds_one_patch_per_wall(name, antmaze_units):
    fig, ax = plt.subplots()
    try:
        draw(ax, name, antmaze_units=antmaze_units)
        assert len(ax.patches) == len(maze_geometry(name).wall_cells)
        g = maze_geometry(name).in_antmaze_units() if antmaze_units else maze_geometry(name)
        x0, x1, y0, y1 = g.extent
        assert ax.get_xlim() == (x0, x1) and ax.get_ylim() == (y0, y1)
    finally:
        plt.close(fig)
