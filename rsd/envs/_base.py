"""The common shape of our envs: a Gymnasium env over one MuJoCo model, plus a batched step kernel.

Each env keeps the Gymnasium(-Robotics) env it is built on (``inner``) and steps it through that env's own
``step`` in :meth:`D4RLFrameEnv.step`. For fast collection (:mod:`rsd.envs.collect`) it also describes one step
as plain array operations on ``(qpos, qvel)`` rows — :meth:`controls`, :attr:`qvel_limit`,
:attr:`frame_skip`, :meth:`observe`, :meth:`xy` — so that many copies of the model can be stepped with
``mj_step`` directly. ``tests/test_env_fastpath.py`` checks that both paths give identical trajectories.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from abc import abstractmethod
from typing import Any

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.utils import seeding
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
RENDER_MODES = ("rgb_array", "human")


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def available_render_modes() -> list[str]:
    """The render modes this machine can serve: ``human`` only where a display exists."""
    return [m for m in RENDER_MODES if m != "human" or has_display()]


def load_triton_before_gl() -> None:
    """Import torch's Triton probe before the first offscreen GL context of the process.

    Mesa's software GL (EGL on a machine without a GPU) and Triton each load their own LLVM, and Triton loaded
    second crashes the process (a segmentation fault in the first ``torch.optim.Adam`` made after a kitchen
    frame was rendered: the optimiser imports ``torch._dynamo``, which imports Triton). In the other order both
    work, so every renderer of this package is made after this call. Without torch (or Triton) it does nothing.
    """
    try:
        import torch._dynamo  # noqa: F401
    except Exception:  # torch is optional for the envs; any import problem is torch's to report later
        pass


def import_gymnasium_robotics_quietly() -> None:
    """Import gymnasium_robotics without the release notice it prints on stderr at import time.

    The notice (farama_notifications) is about the Adroit envs' rewards, which rsd does not use; on every
    `rsd` command it would only confuse. Errors still propagate.
    """
    if "gymnasium_robotics" in sys.modules:
        return
    with contextlib.redirect_stderr(io.StringIO()):
        import gymnasium_robotics  # noqa: F401


class D4RLFrameEnv(gymnasium.Env[NDArray[np.float32], NDArray[np.float32]]):
    """A continuing-task MuJoCo env whose observations and ``info["xy"]`` are in the D4RL frame.

    No reward (always 0), never terminates; the episode length is the caller's (a ``TimeLimit`` wrapper,
    see :func:`rsd.envs.make_env`). Reset noise is drawn from this env's own generator (``self.np_random``,
    seeded by ``seed=`` at construction or by ``reset(seed=...)``), never from numpy's global state.
    """

    metadata: dict[str, Any] = {"render_modes": available_render_modes()}  # noqa: RUF012 - gymnasium's own declaration

    #: Our env name (`rsd.envs.ENV_NAMES`).
    name: str
    #: MuJoCo steps per env step.
    frame_skip: int
    #: |qvel| is clipped to this before every step (PointMaze), or None.
    qvel_limit: float | None = None

    #: True: the camera looks down on the whole floor (the mazes); False: it follows the body (open floor).
    fixed_camera = True
    #: False where one step is not a pure function of (qpos, qvel, action) (the kitchen's control target comes
    #: from the last joint reading): such envs are collected through their Gymnasium ``step`` only.
    batch_kernel = True

    def __init__(self, inner: MujocoEnv, obs_dim: int, action_dim: int, xy_offset: FloatArray,
                 seed: int | None, render_mode: str | None = None, width: int = 480, height: int = 480) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {', '.join(RENDER_MODES)} or None; got {render_mode!r}")
        for name, v in (("width", width), ("height", height)):
            if isinstance(v, bool) or not isinstance(v, int) or not 16 <= v <= 4096:
                raise ValueError(f"{name} must be an int in [16, 4096]; got {v!r}")
        self.render_mode = render_mode
        self.width, self.height = width, height
        self._renderer: Any = None
        #: Shadows and reflections in ``rgb_array`` frames. Off, the kitchen renders 8× faster under Mesa's
        #: software renderer (docs/library.md, "Rendering"); `rsd video` turns them off.
        self.render_shadows = True
        self._viewer: Any = None
        self.inner = inner
        self.model: mujoco.MjModel = inner.model
        self.data: mujoco.MjData = inner.data
        self.frame_skip = int(inner.frame_skip)
        #: Added to the simulator's x, y to give D4RL-frame coordinates.
        self.xy_offset = np.asarray(xy_offset, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(action_dim,), dtype=np.float32)
        self.metadata = {"render_modes": available_render_modes(), "render_fps": int(np.round(1.0 / self.dt))}
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self._closed = False

    @property
    def dt(self) -> float:
        """Simulated seconds per env step."""
        return float(self.model.opt.timestep) * self.frame_skip

    # ---- the batched step kernel (works on [..., n] arrays) -------------------------------------------------

    @abstractmethod
    def controls(self, actions: FloatArray) -> FloatArray:
        """Policy actions in [-1, 1]^A (float64, shape [..., A]) → MuJoCo ``ctrl`` (shape [..., nu])."""

    @abstractmethod
    def observe(self, qpos: FloatArray, qvel: FloatArray) -> NDArray[np.float32]:
        """Observation rows (float32, shape [..., obs_dim]) from state rows."""

    def xy(self, qpos: FloatArray) -> FloatArray:
        """D4RL-frame (x, y) rows from qpos rows."""
        return qpos[..., :2] + self.xy_offset

    # ---- the Gymnasium API ----------------------------------------------------------------------------------

    @abstractmethod
    def _initial_state(self, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        """A reset (qpos, qvel) in the simulator frame, drawn from D4RL's reset distribution."""

    @abstractmethod
    def _advance(self, ctrl: FloatArray) -> None:
        """One env step through the Gymnasium(-Robotics) env we are built on."""

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        qpos, qvel = self._initial_state(self.np_random)
        mujoco.mj_resetData(self.model, self.data)
        self.inner.set_state(qpos, qvel)
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        self._advance(self.controls(self.check_action(action)))
        return self._observation(), 0.0, False, False, self._info()

    def check_action(self, action: Any) -> FloatArray:
        """``action`` as float64 of shape [A], or ValueError naming what is wrong."""
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action must be a float array of shape {self.action_space.shape}: {err}") from None
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        return a

    def _observation(self) -> NDArray[np.float32]:
        return self.observe(self.data.qpos, self.data.qvel)

    def _info(self) -> dict[str, Any]:
        return {"xy": self.xy(self.data.qpos)}

    # ---- rendering ------------------------------------------------------------------------------------------

    def render(self) -> NDArray[np.uint8] | None:
        """An RGB frame [height, width, 3] (``rgb_array``), or the frame shown in a window (``human``).

        Offscreen rendering uses MuJoCo's EGL backend when no display is set (``rsd/__init__.py`` picks it).
        """
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self.render_mode == "human":
            return self._render_human()
        if self._renderer is None:
            load_triton_before_gl()
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._renderer.update_scene(self.data, camera=self._camera())
        if not self.render_shadows:
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return self._renderer.render()

    def _camera(self) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.elevation, cam.azimuth = -90.0, 90.0
        if self.fixed_camera:
            # The whole floor from above: the model's bounding box centre, at a distance that fits its extent.
            cam.lookat[:] = self.model.stat.center
            cam.lookat[2] = 0.0
            cam.distance = 1.3 * float(self.model.stat.extent)
        else:
            cam.lookat[:] = [self.data.qpos[0], self.data.qpos[1], 0.0]
            cam.distance = 8.0
        return cam

    def _render_human(self) -> None:
        if not has_display():
            raise gymnasium.error.DependencyNotInstalled(
                "render_mode='human' needs a display (none is set); use render_mode='rgb_array' and "
                "`rsd video` to record frames on a machine without one")
        if self._viewer is None:
            import mujoco.viewer

            self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
        self._viewer.sync()
        return None

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            if self._renderer is not None:
                self._renderer.close()
                self._renderer = None
            if self._viewer is not None:
                self._viewer.close()
                self._viewer = None
            self.inner.close()


def remove_quietly(path: str | None) -> None:
    """Delete a temporary model file once MuJoCo has compiled it (Gymnasium-Robotics leaves them in /tmp)."""
    if path:
        try:
            os.remove(path)
        except OSError:
            pass
