"""The Gymnasium-Robotics frames are pure translations of D4RL's (docs/reference.md §12.2), reset and walls as D4RL's."""

import numpy as np
import pytest
from gymnasium_robotics.envs.maze import maps

from rsd.envs import antmaze as antmaze_module
from rsd.envs import make_env
from rsd.envs import pointmaze as pointmaze_module
from rsd.envs.maze import LARGE_MAZE, MEDIUM_MAZE

MAZES = ["pointmaze-large", "antmaze-medium", "antmaze-large"]


def gym_cell(env, i, j):
    module = pointmaze_module if env.name.startswith("point") else antmaze_module
    return module.gym_cell(env.geometry, i, j)


@pytest.fixture(scope="module", params=MAZES)
def maze_env(request):
    env = make_env(request.param, seed=0).unwrapped
    yield env
    env.close()


def test_maps_are_gymnasium_robotics_maps():
    assert [list(r) for r in LARGE_MAZE] == maps.LARGE_MAZE
    assert [list(r) for r in MEDIUM_MAZE] == maps.MEDIUM_MAZE


def test_documented_offsets():
    offsets = {name: make_env(name).unwrapped.xy_offset for name in MAZES}
    np.testing.assert_array_equal(offsets["antmaze-large"], [18.0, 12.0])
    np.testing.assert_array_equal(offsets["antmaze-medium"], [10.0, 10.0])
    np.testing.assert_allclose(offsets["pointmaze-large"], [3.8, 5.3], atol=1e-12)


def test_every_free_cell_centre_maps_to_the_d4rl_centre(maze_env):
    inner = maze_env.maze.maze
    geometry = maze_env.geometry
    for i, j in geometry.free_cells:
        gi, gj = gym_cell(maze_env, i, j)
        assert inner.maze_map[gi][gj] == 0
        gym_xy = inner.cell_rowcol_to_xy(np.array([gi, gj]))
        np.testing.assert_allclose(gym_xy + maze_env.xy_offset, geometry.cell_centre(i, j), atol=1e-12)
    for i, j in geometry.wall_cells:
        gi, gj = gym_cell(maze_env, i, j)
        assert inner.maze_map[gi][gj] == 1


def test_compiled_walls_are_our_walls(maze_env):
    """The wall boxes in the compiled MuJoCo model, shifted into the D4RL frame, are exactly ours."""
    model = maze_env.model
    names = [model.geom(k).name for k in range(model.ngeom)]
    ids = [k for k, n in enumerate(names) if n.startswith("block_")]
    centres = model.geom_pos[ids, :2] + maze_env.xy_offset
    half = model.geom_size[ids, :2]
    ours = maze_env.geometry.walls
    got = np.concatenate([centres - half, centres + half], axis=1)
    key = lambda r: np.lexsort(np.round(r, 6).T[::-1])  # noqa: E731
    np.testing.assert_allclose(got[key(got)], ours[key(ours)], atol=1e-9)


def test_point_start_state_is_d4rl_start_distribution():
    env = make_env("pointmaze-large", seed=0)
    starts = np.stack([env.reset()[0] for _ in range(400)]).astype(np.float64)
    q, v = starts[:, :2], starts[:, 2:]
    assert np.all(q >= 0.8 - 1e-6) and np.all(q <= 1.0 + 1e-6)
    np.testing.assert_allclose(q.mean(0), [0.9, 0.9], atol=0.01)
    np.testing.assert_allclose(q.std(0), 0.2 / np.sqrt(12), rtol=0.15)
    np.testing.assert_allclose(v.mean(0), 0.0, atol=0.02)
    np.testing.assert_allclose(v.std(0), 0.1, rtol=0.15)


@pytest.mark.parametrize("name", ["antmaze-medium", "antmaze-large", "ant"])
def test_ant_start_state_is_d4rl_start_distribution(name):
    env = make_env(name, seed=0)
    raw = env.unwrapped
    qpos0 = np.array([0, 0, 0.75, 1, 0, 0, 0] + [0] * 8, dtype=np.float64)
    states = []
    for _ in range(200):
        obs, info = env.reset()
        states.append(np.concatenate([raw.data.qpos, raw.data.qvel]))
        np.testing.assert_allclose(obs[:2], info["xy"], atol=1e-6)
    s = np.stack(states)
    qpos = s[:, :15].copy()
    qpos[:, :2] += raw.xy_offset  # D4RL frame: the ant starts around (0, 0)
    noise = qpos - qpos0
    assert np.all(np.abs(noise) <= 0.1 + 1e-9)
    np.testing.assert_allclose(noise.std(0), 0.2 / np.sqrt(12), rtol=0.2)
    qvel = s[:, 15:]
    np.testing.assert_allclose(qvel.std(), 0.1, rtol=0.1)


@pytest.mark.parametrize(
    ("direction", "axis", "bound"),
    [((-1.0, 0.0), 0, 0.3), ((0.0, -1.0), 1, 0.3), ((1.0, 0.0), 0, 5.3)],
)
def test_point_pushed_into_a_wall_stays_out(direction, axis, bound):
    """From the start cell (1, 1) walls are at q0 ≤ 0.3 (row 0), q1 ≤ 0.3 (col 0) and q0 ≥ 5.3 (row 6)."""
    env = make_env("pointmaze-large", seed=0, max_episode_steps=1000)
    geometry = env.unwrapped.geometry
    obs, _ = env.reset()
    trace = [obs]
    for _ in range(600):
        trace.append(env.step(np.array(direction, dtype=np.float32))[0])
    q = np.stack(trace)[:, :2].astype(np.float64)
    assert not geometry.in_wall(q).any()
    radius = 0.1
    # Soft contacts: hitting the wall at up to 5 m/s (the qvel clip) the ball dents it by a few cm, then it
    # rests on the surface.
    if direction[axis] < 0:
        assert q[:, axis].min() >= bound + radius - 0.06
        assert abs(q[-1, axis] - (bound + radius)) <= 0.01
    else:
        assert q[:, axis].max() <= bound - radius + 0.06
        assert abs(q[-1, axis] - (bound - radius)) <= 0.01
    # qvel is clipped to ±5 before each step (D4RL), so after one it is at most one step's push (~0.24) above.
    assert np.abs(np.stack(trace)[:, 2:]).max() <= 5.3


def test_ant_thrown_at_a_wall_stays_out():
    """The torso (radius 0.25) launched at 8 m/s at the wall of cell (1, 0) (x ≤ −2) stops in front of it."""
    env = make_env("antmaze-large", seed=0)
    raw = env.unwrapped
    env.reset()
    qpos, qvel = raw.data.qpos.copy(), raw.data.qvel.copy()
    qvel[:] = 0.0
    qvel[0] = -8.0
    raw.inner.set_state(qpos, qvel)
    xs = [env.step(np.zeros(8, dtype=np.float32))[4]["xy"][0] for _ in range(30)]
    assert min(xs) >= -2.0 + 0.25 - 0.05
    assert min(xs) <= -1.0  # it did reach the wall
