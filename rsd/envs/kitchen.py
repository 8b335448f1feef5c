"""``kitchen``: the Franka kitchen of D4RL (Relay Policy Learning), on the model Gymnasium-Robotics ships.

The model is Gymnasium-Robotics' ``FrankaKitchen-v1`` (its ``kitchen_env_model.xml``, frame_skip 40, dt 0.08 s),
started from D4RL's initial state, with one of two controls (``control``):

* ``"end_effector"`` (7 actions, METRA's kitchen): the hand is moved through a mocap body welded to
  ``panda0_link7``, added to the model with ``mujoco.MjSpec``. Translation ``0.05·a[:3]`` from the hand's current
  position on each of the 40 substeps; a rotation target fixed once per step, the hand's ZYZ Euler angles minus
  ``a[3:6]``, approached by 5 % of the quaternion difference per substep; the fingers driven to ``+a[6]`` and
  ``-a[6]`` within their ranges (so one finger moves at a time, as in METRA's kitchen). The arm's position servos
  keep target 0, as in METRA's model. The weld's torque scale is :data:`WELD_TORQUESCALE` (docs/envs.md:
  MuJoCo 3 changed how welds are softened, and this value brings the per-step rotation back to METRA's).
* ``"joint_velocity"`` (9 actions, Gymnasium-Robotics' control): joint velocities in [-1, 1] turned into position
  targets within the joints' limits.

Two things differ from Gymnasium-Robotics, both on purpose:

* ``gymnasium.make("FrankaKitchen-v1")`` of gymnasium-robotics 1.4.2 fails at ``reset`` with MuJoCo 4
  (an ``AssertionError`` in ``mujoco_utils.get_joint_qpos``, whose joint-type check no longer matches MuJoCo
  4's enums). This env reads ``qpos`` / ``qvel`` by address instead, so it runs on MuJoCo 4, which the mazes'
  batched collection needs.
* No observation noise by default (``robot_noise_ratio=0``; Gymnasium-Robotics and D4RL add 1 % uniform
  noise to the robot's joints, and the next control target is computed from that noisy reading).

Observations, by ``obs_type``:

* ``"state"`` (39, float32): robot joint positions (9), robot joint velocities (9), the objects' joint positions
  (21: burner knobs, light switch, slide and hinge cabinets, microwave, the kettle's free joint) — all of D4RL's
  ``qpos`` and the robot's ``qvel``.
* ``"pixels"`` (64·64·3·``frame_stack``, uint8): METRA's kitchen observation — a 64×64 RGB frame from LEXA's
  kitchen camera, the last ``frame_stack`` frames stacked on the channel axis (oldest first; a reset repeats
  its frame), flattened in height, width, channel order (:data:`PIXEL_SIZE`, :func:`pixel_shape`).

``info["xy"]`` is the first two arm joints, the coordinates METRA's kitchen plots its trajectories in;
``info["state"]`` the 39 state values whatever ``obs_type`` is; ``info["tasks"]`` which of :data:`TASKS` the
current state achieves. CoverCoords means nothing here, the score is the tasks completed (:data:`TASKS`,
:func:`task_success`, :attr:`KitchenEnv.tasks_done`).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from rsd._gym_ids import KITCHEN_TASKS
from rsd.envs._base import (
    D4RLFrameEnv,
    FloatArray,
    import_gymnasium_robotics_quietly,
    load_triton_before_gl,
)

#: D4RL's initial kitchen state (Gymnasium-Robotics' ``KitchenEnv`` sets the same ``init_qpos``).
INIT_QPOS = np.array([
    1.48388023e-01, -1.76848573e00, 1.84390296e00, -2.47685760e00, 2.60252026e-01, 7.12533105e-01,
    1.59515394e00, 4.79267505e-02, 3.71350919e-02, -2.66279850e-04, -5.18043486e-05, 3.12877220e-05,
    -4.51199853e-05, -3.90842156e-06, -4.22629655e-05, 6.28065475e-05, 4.04984708e-05, 4.62730939e-04,
    -2.26906415e-04, -4.65501369e-04, -6.44129196e-03, -1.77048263e-03, 1.08009684e-03, -2.69397440e-01,
    3.50383255e-01, 1.61944683e00, 1.00618764e00, 4.06395120e-03, -6.62095997e-03, -2.68278933e-04,
])
ROBOT_JOINTS = 9
OBS_DIM = 2 * ROBOT_JOINTS + (len(INIT_QPOS) - ROBOT_JOINTS)  # 39
#: The two controls (module docstring); ``end_effector`` is METRA's.
CONTROLS: tuple[str, ...] = ("end_effector", "joint_velocity")
ACTION_DIMS: dict[str, int] = {"end_effector": 7, "joint_velocity": 9}
ACTION_DIM = ACTION_DIMS["joint_velocity"]
#: METRA's kitchen action gains: metres of mocap offset per unit action and substep, and the fraction of the
#: quaternion difference to the rotation target closed per substep.
EE_TRANSLATION_GAIN = 0.05
EE_ROTATION_GAIN = 0.05
#: The weld of METRA's model (``franka_kitchen_ee_ctrl.xml``): solref and solimp.
WELD_SOLREF = (0.02, 1.0)
WELD_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
#: The weld's torque scale (MuJoCo ≥ 3's ``eq_data[10]``). With 1, a unit rotation action turned the hand 2.6×
#: as far per step as in METRA's kitchen on MuJoCo 2.2; 5 matches it (docs/envs.md, "End-effector control", and
#: ``benches/python/kitchen_ee_calibration.py``).
WELD_TORQUESCALE = 5.0
OBS_TYPES: tuple[str, ...] = ("state", "pixels")
#: Side of a pixel observation's frames (METRA's kitchen renders 64×64).
PIXEL_SIZE = 64
DEFAULT_FRAME_STACK = 3
#: LEXA's kitchen camera (the one METRA's pixel observations come from).
PIXEL_CAMERA = {"distance": 1.86, "lookat": (-0.3, 0.5, 2.0), "azimuth": 90.0, "elevation": -60.0}


def pixel_shape(frame_stack: int = DEFAULT_FRAME_STACK) -> tuple[int, int, int]:
    """(height, width, channels) of a pixel observation with ``frame_stack`` frames."""
    return (PIXEL_SIZE, PIXEL_SIZE, 3 * frame_stack)


def obs_size(obs_type: str, frame_stack: int = DEFAULT_FRAME_STACK) -> int:
    """Values in one observation of ``obs_type`` (39 for state, 64·64·3·frame_stack for pixels)."""
    check_obs_type(obs_type, frame_stack)
    return OBS_DIM if obs_type == "state" else int(np.prod(pixel_shape(frame_stack)))


def check_control(control: str) -> str:
    if control not in CONTROLS:
        raise ValueError(f"kitchen control must be one of {', '.join(CONTROLS)}; got {control!r}")
    return control


def zyz_euler(quat: NDArray[Any]) -> FloatArray:
    """ZYZ Euler angles (α, β, γ) of a unit quaternion (w, x, y, z), with q = Rz(α)·Ry(β)·Rz(γ).

    The convention of ``numpy-quaternion``'s ``as_euler_angles``, which METRA's kitchen uses for its rotation
    target; :func:`zyz_quat` is its inverse (up to the quaternion's sign)."""
    w, x, y, z = np.asarray(quat, dtype=np.float64)
    n = w * w + x * x + y * y + z * z
    a, b = np.arctan2(z, w), np.arctan2(-x, y)
    beta = 2.0 * np.arccos(np.sqrt(np.clip((w * w + z * z) / n, 0.0, 1.0)))
    return np.array([a + b, beta, a - b])


def zyz_quat(angles: NDArray[Any]) -> FloatArray:
    """The unit quaternion (w, x, y, z) of ZYZ Euler angles (α, β, γ): Rz(α)·Ry(β)·Rz(γ)."""
    alpha, beta, gamma = np.asarray(angles, dtype=np.float64)
    cb, sb = np.cos(beta / 2), np.sin(beta / 2)
    return np.array([cb * np.cos((alpha + gamma) / 2), -sb * np.sin((alpha - gamma) / 2),
                     sb * np.cos((alpha - gamma) / 2), cb * np.sin((alpha + gamma) / 2)])


def end_effector_model(xml_path: str, torquescale: float = WELD_TORQUESCALE) -> mujoco.MjModel:
    """The kitchen model at ``xml_path`` with METRA's mocap body welded to ``panda0_link7``.

    The weld's anchor and relative pose are set after compiling (anchor at the link's origin, identity pose):
    MjSpec's defaults would anchor it elsewhere and pull the hand away from the mocap."""
    spec = mujoco.MjSpec.from_file(xml_path)
    spec.worldbody.add_body(name="mocap", mocap=True)
    spec.add_equality(type=mujoco.mjtEq.mjEQ_WELD, name="mocap_weld", name1="mocap", name2=HAND_BODY,
                      objtype=mujoco.mjtObj.mjOBJ_BODY, solref=list(WELD_SOLREF), solimp=list(WELD_SOLIMP))
    model = spec.compile()
    weld = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, "mocap_weld")
    model.eq_data[weld, :10] = [0, 0, 0, 0, 0, 0, 1, 0, 0, 0]
    model.eq_data[weld, 10] = torquescale
    return model


#: The body the end effector's mocap is welded to (METRA's model: ``panda0_link7``).
HAND_BODY = "panda0_link7"


def check_obs_type(obs_type: str, frame_stack: int) -> None:
    if obs_type not in OBS_TYPES:
        raise ValueError(f"obs_type must be one of {', '.join(OBS_TYPES)}; got {obs_type!r}")
    if isinstance(frame_stack, bool) or not isinstance(frame_stack, int) or not 1 <= frame_stack <= 16:
        raise ValueError(f"frame_stack must be an int in [1, 16]; got {frame_stack!r}")


class RendererUnavailable(RuntimeError):
    """Offscreen rendering does not work on this machine (pixel observations need it)."""


def make_pixel_renderer(model: mujoco.MjModel, size: int = PIXEL_SIZE) -> mujoco.Renderer:
    """A ``size``×``size`` offscreen renderer without shadow maps or multisampling, or
    :class:`RendererUnavailable` saying how to get one.

    Why without: with Mesa's software EGL (no GPU) the kitchen model's 4096² shadow maps of 4 lights and 8×
    multisampling made one 64×64 frame take ~790 ms; without both it takes ~50 ms (measured with two training
    runs on the machine's two cores). The model's own settings are restored after the renderer is made, so
    ``render()`` (videos) keeps them."""
    load_triton_before_gl()
    shadow, samples = model.vis.quality.shadowsize, model.vis.quality.offsamples
    model.vis.quality.shadowsize, model.vis.quality.offsamples = 0, 0
    try:
        return mujoco.Renderer(model, size, size)
    except Exception as err:  # MuJoCo raises different types per GL backend (FatalError, RuntimeError, …)
        import os

        backend = os.environ.get("MUJOCO_GL", "(unset)")
        raise RendererUnavailable(
            f"pixel observations need offscreen rendering, which failed with MUJOCO_GL={backend}: {err}. On a "
            "machine without a display, install EGL with Mesa (Debian: libegl1 libgl1-mesa-dri; `make setup` does "
            "it) and leave MUJOCO_GL unset or set it to egl, or use obs_type=state"
        ) from err
    finally:
        model.vis.quality.shadowsize, model.vis.quality.offsamples = shadow, samples


def check_pixel_renderer() -> None:
    """Raise :class:`RendererUnavailable` unless a 64×64 offscreen frame can be rendered here (a tiny model)."""
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    renderer = make_pixel_renderer(model)
    try:
        renderer.update_scene(mujoco.MjData(model))
        renderer.render()
    except Exception as err:
        raise RendererUnavailable(f"offscreen rendering failed: {err}") from err
    finally:
        renderer.close()

#: The seven tasks, in the order of the evaluation columns, and METRA's six (rsd._gym_ids says which).
TASKS: tuple[str, ...] = KITCHEN_TASKS
METRA_TASKS: tuple[str, ...] = KITCHEN_TASKS[:6]


def _obs_index(qpos_index: int) -> int:
    """Where D4RL's ``qpos[i]`` of an object joint sits in the observation (after the robot's qpos and qvel)."""
    return qpos_index + ROBOT_JOINTS


def task_success(obs: NDArray[Any]) -> NDArray[np.bool_]:
    """Which of :data:`TASKS` each observation row achieves, bool ``[..., 7]``.

    The tests are LEXA's kitchen ``compute_success`` (the kitchen METRA's score wraps), on D4RL's ``qpos``:
    bottom burner knob ``qpos[9] < -0.38``; top burner knob ``qpos[13] < -0.38``; light switch
    ``qpos[17] < -0.25``; slide cabinet ``|qpos[19] - 0.37| < 0.1``; hinge cabinet ``|qpos[21] - 0.5| < 0.2``;
    microwave ``|qpos[22] + 0.5| < 0.2``; kettle ``‖qpos[23:25] - (-0.23, 0.75)‖ < 0.2``.
    """
    o = np.asarray(obs, dtype=np.float64)
    if o.shape[-1] != OBS_DIM:
        raise ValueError(f"kitchen observations have {OBS_DIM} values, got shape {o.shape}")

    def q(i: int) -> NDArray[np.float64]:
        return o[..., _obs_index(i)]

    kettle_xy = o[..., _obs_index(23):_obs_index(25)]
    done = [
        q(9) < -0.38,
        q(17) < -0.25,
        np.abs(q(19) - 0.37) < 0.1,
        np.abs(q(21) - 0.5) < 0.2,
        np.abs(q(22) + 0.5) < 0.2,
        np.linalg.norm(kettle_xy - np.array([-0.23, 0.75]), axis=-1) < 0.2,
        q(13) < -0.38,
    ]
    return np.stack(done, axis=-1)


class KitchenEnv(D4RLFrameEnv):
    """The Franka kitchen with state or pixel observations; stepped through its own Gymnasium env only (no batch
    kernel: the next control target depends on the current joint positions).

    :attr:`tasks_done` records which tasks some state since the last reset achieved (the evaluation's score)."""

    name = "kitchen"
    batch_kernel = False

    def __init__(self, seed: int | None = None, render_mode: str | None = None, width: int = 480,
                 height: int = 480, robot_noise_ratio: float = 0.0, obs_type: str = "state",
                 frame_stack: int = DEFAULT_FRAME_STACK, control: str = "end_effector",
                 weld_torquescale: float = WELD_TORQUESCALE) -> None:
        check_obs_type(obs_type, frame_stack)
        self.control = check_control(control)
        self.obs_type = obs_type
        self.frame_stack = frame_stack
        self._pixel_renderer: Any = None
        self._frames: list[NDArray[np.uint8]] = []
        #: bool [7]: the tasks (:data:`TASKS`) some state since the last reset achieved.
        self.tasks_done = np.zeros(len(TASKS), dtype=bool)
        import_gymnasium_robotics_quietly()
        from gymnasium_robotics.envs.franka_kitchen.franka_env import FrankaRobot

        class _Robot(FrankaRobot):  # type: ignore[misc]
            """FrankaRobot reading the robot's joints by address (its own reader asserts on MuJoCo 4)."""

            def _get_obs(self) -> FloatArray:
                qpos = self.data.qpos[:ROBOT_JOINTS].copy()
                qvel = self.data.qvel[:ROBOT_JOINTS].copy()
                noise = self.robot_noise_ratio
                if noise:
                    qpos += noise * self.robot_pos_noise_amp[:9] * self.np_random.uniform(-1.0, 1.0, qpos.shape)
                    qvel += noise * self.robot_vel_noise_amp[:9] * self.np_random.uniform(-1.0, 1.0, qvel.shape)
                self._last_robot_qpos = qpos
                return np.concatenate([qpos, qvel])

        self.robot = _Robot(model_path="../assets/kitchen_franka/kitchen_assets/kitchen_env_model.xml",
                            robot_noise_ratio=float(robot_noise_ratio))
        if self.robot.model.nq != len(INIT_QPOS):
            raise RuntimeError(f"the kitchen model has {self.robot.model.nq} qpos values, expected {len(INIT_QPOS)}")
        if control == "end_effector":  # the same model with METRA's mocap and weld; the robot steps it unchanged
            self.robot.model = end_effector_model(self.robot.fullpath, weld_torquescale)
            self.robot.data = mujoco.MjData(self.robot.model)
            self._hand = mujoco.mj_name2id(self.robot.model, mujoco.mjtObj.mjOBJ_BODY, HAND_BODY)
            finger = self.robot.model.actuator_ctrlrange[7:9]
            self._finger_low, self._finger_high = finger[:, 0].copy(), finger[:, 1].copy()
        super().__init__(self.robot, obs_dim=OBS_DIM, action_dim=ACTION_DIMS[control], xy_offset=np.zeros(2),
                         seed=seed, render_mode=render_mode, width=width, height=height)
        if obs_type == "pixels":
            self._pixel_renderer = make_pixel_renderer(self.model)
            self.observation_space = spaces.Box(0, 255, shape=(obs_size(obs_type, frame_stack),), dtype=np.uint8)

    def controls(self, actions: FloatArray) -> FloatArray:
        return np.clip(actions, -1.0, 1.0)

    def observe(self, qpos: FloatArray, qvel: FloatArray) -> NDArray[np.float32]:
        return np.concatenate(
            [qpos[..., :ROBOT_JOINTS], qvel[..., :ROBOT_JOINTS], qpos[..., ROBOT_JOINTS:]], axis=-1
        ).astype(np.float32)

    def _initial_state(self, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        return INIT_QPOS.copy(), np.zeros(self.model.nv)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        self._frames = []
        self.tasks_done = np.zeros(len(TASKS), dtype=bool)
        result = super().reset(seed=seed, options=options)
        self.robot._np_random = self.np_random  # the robot's observation noise (if any) from this env's stream
        self.robot._get_obs()  # the control target of the first step starts from the reset pose
        self._initial_mocap()
        return result

    def _initial_mocap(self) -> None:
        """The mocap on the hand (after the reset's forward pass), as METRA's reset places it."""
        if self.control == "end_effector":
            self.data.mocap_pos[0] = self.data.xpos[self._hand]
            self.data.mocap_quat[0] = self.data.xquat[self._hand]

    def _advance(self, ctrl: FloatArray) -> None:
        if self.control == "joint_velocity":
            self.robot.step(ctrl)
            return
        data, hand = self.data, self._hand
        target = zyz_quat(zyz_euler(data.xquat[hand]) - ctrl[3:6])  # fixed for the whole step
        fingers = np.clip([ctrl[6], -ctrl[6]], self._finger_low, self._finger_high)
        for _ in range(self.frame_skip):
            # The hand's pose from the last kinematics pass, as METRA reads body_xpos / body_xquat.
            data.mocap_pos[0] = data.xpos[hand] + EE_TRANSLATION_GAIN * ctrl[:3]
            data.mocap_quat[0] = data.xquat[hand] + EE_ROTATION_GAIN * (target - data.xquat[hand])
            data.ctrl[7:9] = fingers
            mujoco.mj_step(self.model, data)

    def hand_pose(self) -> tuple[FloatArray, FloatArray]:
        """Position and quaternion (w, x, y, z) of ``panda0_link7`` (the body the end effector moves)."""
        hand = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, HAND_BODY)
        return self.data.xpos[hand].copy(), self.data.xquat[hand].copy()

    def _observation(self) -> NDArray[Any]:
        state = self.observe(self.data.qpos, self.data.qvel)
        self.tasks_done |= task_success(state)
        if self.obs_type == "state":
            return state
        frame = self._pixel_frame()
        if not self._frames:  # a reset: the stack starts as copies of the first frame (METRA's frame stack)
            self._frames = [frame] * self.frame_stack
        else:
            self._frames = [*self._frames[1:], frame]
        return np.concatenate(self._frames, axis=-1).reshape(-1)

    def _pixel_frame(self) -> NDArray[np.uint8]:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.distance, cam.azimuth = PIXEL_CAMERA["distance"], PIXEL_CAMERA["azimuth"]
        cam.elevation = PIXEL_CAMERA["elevation"]
        cam.lookat[:] = PIXEL_CAMERA["lookat"]
        self._pixel_renderer.update_scene(self.data, camera=cam)
        frame: NDArray[np.uint8] = self._pixel_renderer.render()
        return frame

    def _info(self) -> dict[str, Any]:
        state = self.observe(self.data.qpos, self.data.qvel)
        return {"xy": self.xy(self.data.qpos), "state": state, "tasks": task_success(state)}

    def close(self) -> None:
        if self._pixel_renderer is not None:
            self._pixel_renderer.close()
            self._pixel_renderer = None
        super().close()

    def _camera(self) -> mujoco.MjvCamera:
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        # Gymnasium-Robotics' default kitchen view.
        cam.distance, cam.azimuth, cam.elevation = 2.2, 70.0, -35.0
        cam.lookat[:] = [-0.2, 0.5, 2.0]
        return cam
