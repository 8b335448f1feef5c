"""``ant``: the open-floor Ant of LSD / METRA, on Gymnasium's Ant-v5 model unchanged.

Gymnasium's ``ant.xml`` is the model LSD and METRA use (timestep 0.01, RK4, gear 150, ctrl ±1) with
frame_skip 5 (dt 0.05 s). Observation (29, float32): qpos[0:15] (x, y included) and qvel[0:14], METRA's
``expose_all_qpos`` layout, which is also D4RL's antmaze order. Reset: ``qpos = qpos0 + U(±0.1)^15``,
``qvel ~ N(0, 0.1²)^14``. Never terminates (the unhealthy-torso termination of Ant-v5 is off).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rsd.envs._base import D4RLFrameEnv, FloatArray
from rsd.envs.antmaze import ant_initial_state, ant_observation


class AntEnv(D4RLFrameEnv):
    """Open-floor Ant with x, y in the observation; ``info["xy"]`` is the torso position."""

    name = "ant"

    #: the floor is open: the camera follows the ant
    fixed_camera = False

    def __init__(self, seed: int | None = None, render_mode: str | None = None, width: int = 480,
                 height: int = 480) -> None:
        from gymnasium.envs.mujoco.ant_v5 import AntEnv as GymAnt

        self.ant = GymAnt(include_cfrc_ext_in_observation=False, exclude_current_positions_from_observation=False,
                          terminate_when_unhealthy=False)
        super().__init__(self.ant, obs_dim=29, action_dim=8, xy_offset=np.zeros(2), seed=seed,
                         render_mode=render_mode, width=width, height=height)

    def controls(self, actions: FloatArray) -> FloatArray:
        return np.clip(actions, -1.0, 1.0)

    def observe(self, qpos: FloatArray, qvel: FloatArray) -> NDArray[np.float32]:
        return ant_observation(self.xy(qpos), qpos, qvel)

    def _initial_state(self, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        return ant_initial_state(rng, self.model.qpos0.copy(), self.model.nv)

    def _advance(self, ctrl: FloatArray) -> None:
        self.ant.step(ctrl)
