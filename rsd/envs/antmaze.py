"""``antmaze-medium`` and ``antmaze-large``: D4RL antmaze rebuilt on Gymnasium-Robotics' AntMaze (docs/reference.md §1.2, §12).

Gymnasium's ant model differs from D4RL's in four places (docs/reference.md §12.3); we edit Gymnasium's own ``ant.xml``
at load time to D4RL's values — timestep 0.02 (RK4 in both), every geom's
contact ``solref=(.02, 1)`` and ``solimp=(.8, .8, .01)``, 8 motors with gear 1 and ``ctrlrange ±30`` — so
with frame_skip 5 one env step is 0.1 s and the policy's [-1, 1] action maps to ±30 torque, as D4RL's
``NormalizedBoxEnv`` does. The rest of the model (bodies, joints, ranges, armature, damping, friction,
density) is the same in both files.

The map is handed to Gymnasium-Robotics with its rows reversed, which makes the Gymnasium frame a pure
translation of D4RL's: large ``x_d = x + 18, y_d = y + 12``; medium ``x_d = x + 10, y_d = y + 10``.
Observation (29, float32, D4RL order): torso x, y (D4RL frame), z, quaternion (w, x, y, z), 8 hinge angles,
6 torso velocities, 8 hinge velocities. Reset: ``qpos = qpos0 + U(±0.1)^15`` around (0, 0),
``qvel ~ N(0, 0.1²)^14``. D4RL's "reached the fixed goal" termination is not reproduced (docs/reference.md §12.3 item 5).
"""

from __future__ import annotations

import os
import tempfile
from xml.etree import ElementTree

import gymnasium
import numpy as np
from numpy.typing import NDArray

from rsd.envs._base import (
    D4RLFrameEnv,
    FloatArray,
    import_gymnasium_robotics_quietly,
    remove_quietly,
)
from rsd.envs.maze import ANTMAZE_LARGE, ANTMAZE_MEDIUM, MazeGeometry

GYMNASIUM_ANT_XML = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "ant.xml")

# D4RL's locomotion ant.xml (docs/reference.md §1.2, §12.3).
D4RL_TIMESTEP = 0.02
D4RL_SOLREF = (0.02, 1.0)
# D4RL sets three solimp values; the last two stay at MuJoCo's defaults (midpoint 0.5, power 2).
D4RL_SOLIMP = (0.8, 0.8, 0.01, 0.5, 2.0)
D4RL_GEAR = 1.0
D4RL_CTRL_LIMIT = 30.0

RESET_NOISE = 0.1
ANT_QPOS_DIM = 15
ANT_QVEL_DIM = 14


def d4rl_ant_xml(source: str = GYMNASIUM_ANT_XML) -> str:
    """Gymnasium's ant model with D4RL's physics, as MJCF text.

    Edited as XML rather than through ``MjSpec.to_xml``, which rewrites the geometry with 6 significant
    digits (leg masses then differ from Gymnasium's by ~2e-6). The contact parameters go on the default
    geom class, which every geom of the file uses, and so do the wall boxes Gymnasium-Robotics appends to
    the world later, as D4RL's own walls do.
    """
    tree = ElementTree.parse(source)
    root = tree.getroot()
    option = _one(root, "option")
    option.set("timestep", repr(D4RL_TIMESTEP))
    default_geom = _one(root, "default/geom")
    default_geom.set("solref", _floats(D4RL_SOLREF))
    default_geom.set("solimp", _floats(D4RL_SOLIMP))
    for geom in root.iter("geom"):
        if geom is not default_geom and ("solref" in geom.attrib or "solimp" in geom.attrib):
            raise ValueError(f"{source}: geom {geom.get('name')!r} overrides the contact defaults")
    motors = root.findall("actuator/motor")
    if len(motors) != 8:
        raise ValueError(f"{source}: expected 8 motors, found {len(motors)}")
    for motor in motors:
        motor.set("gear", repr(D4RL_GEAR))
        motor.set("ctrlrange", _floats((-D4RL_CTRL_LIMIT, D4RL_CTRL_LIMIT)))
        motor.set("ctrllimited", "true")
    return ElementTree.tostring(root, encoding="unicode")


def _one(root: ElementTree.Element, path: str) -> ElementTree.Element:
    found = root.findall(path)
    if len(found) != 1:
        raise ValueError(f"Gymnasium's ant model: expected one <{path}>, found {len(found)}")
    return found[0]


def _floats(values: tuple[float, ...]) -> str:
    return " ".join(repr(float(v)) for v in values)


def gym_map(geometry: MazeGeometry) -> list[list[int]]:
    """The map we give Gymnasium-Robotics: the D4RL map with its rows reversed."""
    return [list(row) for row in reversed(geometry.grid)]


def gym_cell(geometry: MazeGeometry, i: int, j: int) -> tuple[int, int]:
    """D4RL antmaze cell (row i, col j) → the Gymnasium-Robotics cell of :func:`gym_map`."""
    return geometry.shape[0] - 1 - i, j


def ant_observation(xy: FloatArray, qpos: FloatArray, qvel: FloatArray) -> NDArray[np.float32]:
    """The 29-dim D4RL ant observation rows: (x, y), qpos[2:15], qvel[0:14]."""
    return np.concatenate([xy, qpos[..., 2:ANT_QPOS_DIM], qvel[..., :ANT_QVEL_DIM]], axis=-1).astype(np.float32)


def ant_initial_state(rng: np.random.Generator, qpos0: FloatArray, nv: int) -> tuple[FloatArray, FloatArray]:
    """D4RL's / LSD's ant reset: every qpos entry (quaternion included) + U(±0.1), qvel ~ N(0, 0.1²)."""
    qpos = qpos0 + rng.uniform(-RESET_NOISE, RESET_NOISE, size=qpos0.shape)
    qvel = RESET_NOISE * rng.standard_normal(nv)
    return qpos, qvel


class AntMazeEnv(D4RLFrameEnv):
    """D4RL antmaze-{medium,large}-diverse in its own frame, on Gymnasium-Robotics' AntMaze with D4RL's ant."""

    def __init__(self, maze: str = "large", seed: int | None = None, render_mode: str | None = None,
                 width: int = 480, height: int = 480) -> None:
        import_gymnasium_robotics_quietly()
        from gymnasium_robotics.envs.maze.ant_maze_v5 import AntMazeEnv as GymAntMaze

        geometries = {"large": ANTMAZE_LARGE, "medium": ANTMAZE_MEDIUM}
        if maze not in geometries:
            raise ValueError(f"maze must be one of {sorted(geometries)}, got {maze!r}")
        self.geometry = geometries[maze]
        self.name = self.geometry.name
        with tempfile.NamedTemporaryFile("w", suffix="_d4rl_ant.xml", delete=False) as f:
            f.write(d4rl_ant_xml())
        try:
            self.maze = GymAntMaze(maze_map=gym_map(self.geometry), xml_file=f.name, continuing_task=True,
                                   reset_target=False, include_cfrc_ext_in_observation=False)
        finally:
            remove_quietly(f.name)
        remove_quietly(self.maze.tmp_xml_file_path)
        start = gym_cell(self.geometry, *self.geometry.start_cell)
        goal = gym_cell(self.geometry, *self.geometry.goal_cell)
        # Place Gymnasium-Robotics' goal marker in D4RL's 'g' cell once; it has no physical effect.
        self.maze.reset(seed=0, options={"reset_cell": np.array(start), "goal_cell": np.array(goal)})
        offset = self.geometry.start_xy - self.maze.maze.cell_rowcol_to_xy(np.array(start))
        super().__init__(self.maze.ant_env, obs_dim=29, action_dim=8, xy_offset=offset, seed=seed,
                         render_mode=render_mode, width=width, height=height)

    def controls(self, actions: FloatArray) -> FloatArray:
        return D4RL_CTRL_LIMIT * np.clip(actions, -1.0, 1.0)

    def observe(self, qpos: FloatArray, qvel: FloatArray) -> NDArray[np.float32]:
        return ant_observation(self.xy(qpos), qpos, qvel)

    def _initial_state(self, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        qpos, qvel = ant_initial_state(rng, self.model.qpos0.copy(), self.model.nv)
        # qpos0 has the torso at (0, 0): D4RL's start, i.e. the start cell's centre in the D4RL frame.
        qpos[:2] += self.geometry.start_xy - self.xy_offset
        return qpos, qvel

    def _advance(self, ctrl: FloatArray) -> None:
        self.maze.step(ctrl)
