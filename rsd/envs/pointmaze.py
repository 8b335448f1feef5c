"""``pointmaze-large``: D4RL maze2d-large rebuilt on Gymnasium-Robotics' PointMaze (docs/reference.md §1.3, §12).

The point model of Gymnasium-Robotics is D4RL's (timestep 0.01, Euler, damping 1, gear 100, ctrl ±1, qvel
clipped to ±5 before every step, frame_skip 1). We hand it the map transposed and with its rows reversed,
which makes its frame a pure translation of D4RL's qpos frame: ``q0 = x + 3.8``, ``q1 = y + 5.3``
(docs/reference.md §12.2). Observation ``[q0, q1, v0, v1]`` (float32); actions in [-1, 1]² with a0 driving q0.
Reset as RSD uses it: ``q = (0.9, 0.9) + U(±0.1)²``, ``v ~ N(0, 0.1²)²``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rsd.envs._base import (
    D4RLFrameEnv,
    FloatArray,
    import_gymnasium_robotics_quietly,
    remove_quietly,
)
from rsd.envs.maze import POINTMAZE_LARGE, MazeGeometry

#: RSD's `reset_to_location([0.9, 0.9])` (docs/reference.md §1.1), inside the start cell whose centre is (0.8, 0.8).
RESET_Q = (0.9, 0.9)
RESET_NOISE = 0.1
QVEL_LIMIT = 5.0


def gym_map(geometry: MazeGeometry) -> list[list[int]]:
    """The map we give Gymnasium-Robotics: the D4RL map transposed, rows reversed (12 rows × 9 cols)."""
    transposed = list(zip(*geometry.grid))
    return [list(row) for row in reversed(transposed)]


def gym_cell(geometry: MazeGeometry, i: int, j: int) -> tuple[int, int]:
    """D4RL maze2d cell (row i, col j) → the Gymnasium-Robotics cell of :func:`gym_map`."""
    columns = geometry.shape[1]
    return columns - 1 - j, i


class PointMazeEnv(D4RLFrameEnv):
    """D4RL maze2d-large in its own frame, on Gymnasium-Robotics' PointMaze."""

    name = "pointmaze-large"
    qvel_limit = QVEL_LIMIT

    def __init__(self, seed: int | None = None, render_mode: str | None = None, width: int = 480,
                 height: int = 480) -> None:
        import_gymnasium_robotics_quietly()
        from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv as GymPointMaze

        self.geometry = POINTMAZE_LARGE
        self.maze = GymPointMaze(maze_map=gym_map(self.geometry), continuing_task=True, reset_target=False)
        remove_quietly(self.maze.tmp_xml_file_path)
        start = gym_cell(self.geometry, *self.geometry.start_cell)
        goal = gym_cell(self.geometry, *self.geometry.goal_cell)
        # Place Gymnasium-Robotics' goal marker in D4RL's 'g' cell once; it has no physical effect.
        self.maze.reset(seed=0, options={"reset_cell": np.array(start), "goal_cell": np.array(goal)})
        offset = self.geometry.start_xy - self.maze.maze.cell_rowcol_to_xy(np.array(start))
        super().__init__(self.maze.point_env, obs_dim=4, action_dim=2, xy_offset=offset, seed=seed,
                         render_mode=render_mode, width=width, height=height)

    def controls(self, actions: FloatArray) -> FloatArray:
        return np.clip(actions, -1.0, 1.0)

    def observe(self, qpos: FloatArray, qvel: FloatArray) -> NDArray[np.float32]:
        return np.concatenate([self.xy(qpos), qvel[..., :2]], axis=-1).astype(np.float32)

    def _initial_state(self, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        q = np.asarray(RESET_Q) + rng.uniform(-RESET_NOISE, RESET_NOISE, size=self.model.nq)
        v = RESET_NOISE * rng.standard_normal(self.model.nv)
        return q - self.xy_offset, v

    def _advance(self, ctrl: FloatArray) -> None:
        self.maze.step(ctrl)
