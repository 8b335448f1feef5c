"""Vectorised rollouts: B envs stepped in lockstep, one batched policy call per step.

    collector = Collector.make("antmaze-large", num_envs=16, seed=0)      # 300 steps per path
    paths = collector.collect(policy, skills)                             # skills: [16, d]
    buffer.add_paths(paths.obs, paths.next_obs, paths.actions, paths.skills, paths.dones)   # or add_path per b
    coverage.add(paths.xy[:, 1:].reshape(-1, 2))                          # docs/reference.md §8.1 leaves out the start

Every collect resets all envs (each from its own seeded stream), gives path ``b`` the fixed skill
``skills[b]`` and runs exactly ``max_episode_steps`` steps; the last step of every path has ``done = 1``
(the time limit is treated as terminal, docs/reference.md §3).

Backends (all give identical trajectories; ``tests/test_env_fastpath.py`` checks it):

* ``"auto"`` (default): ``"batch"`` where MuJoCo has ``mujoco.batch`` (MuJoCo ≥ 4), else ``"loop"``.
* ``"batch"``: the envs' states are copied into a :class:`mujoco.batch.Batch` and stepped with
  ``mj_step`` in C, ``threads`` at a time with the GIL released, then copied back into the envs.
* ``"loop"``: ``mj_step`` on each env's own ``MjData`` from Python (for MuJoCo builds without ``batch``).
* ``"gym"``: ``env.step`` through the full Gymnasium wrapper stack (the reference; slow).
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import gymnasium
import mujoco
import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from rsd.envs import DEFAULT_MAX_EPISODE_STEPS, D4RLFrameEnv, make_env
from rsd.envs.registry import CoverageInfo

Backend = Literal["auto", "batch", "loop", "gym"]
BACKENDS: tuple[str, ...] = ("auto", "batch", "loop", "gym")


class Policy(Protocol):
    """What :meth:`Collector.collect` calls once per step for all B envs.

    ``obs``: float32 ``[B, obs_dim]``; ``skills``: float32 ``[B, d]`` (the same every step of a path);
    ``deterministic``: return the mode (e.g. ``tanh(mean)``) instead of a sample. Returns actions
    ``[B, A]`` in [-1, 1] (values outside are clipped by the env). Called under ``torch.inference_mode()``
    with tensors on the collector's device; any ``torch.nn.Module`` with this ``forward`` fits.
    """

    def __call__(self, obs: torch.Tensor, skills: torch.Tensor, deterministic: bool) -> torch.Tensor: ...


@dataclass(frozen=True)
class Paths:
    """B paths of T steps each, as arrays ready for ``TransitionBuffer.add_path`` (one path per row b)."""

    #: float32 [B, T, obs_dim]: the observation each action was taken in (``obs[:, 0]`` is the reset).
    obs: NDArray[np.float32]
    #: float32 [B, T, obs_dim]: the observation after each action.
    next_obs: NDArray[np.float32]
    #: float32 [B, T, A]: the policy's actions, as it returned them.
    actions: NDArray[np.float32]
    #: float32 [B, T, d]: each path's fixed skill, repeated per step.
    skills: NDArray[np.float32]
    #: float32 [B, T]: 0, and 1 at the last step (time limit treated as terminal).
    dones: NDArray[np.float32]
    #: float64 [B, T + 1, 2]: D4RL-frame position at reset (``xy[:, 0]``) and after every step.
    xy: NDArray[np.float64]

    def __post_init__(self) -> None:
        b, t = self.dones.shape
        expected = {"obs": (b, t), "next_obs": (b, t), "actions": (b, t), "skills": (b, t), "xy": (b, t + 1)}
        for field, lead in expected.items():
            if getattr(self, field).shape[:2] != lead:
                raise ValueError(f"Paths.{field} has shape {getattr(self, field).shape}, expected {lead} + (...)")

    @property
    def num_paths(self) -> int:
        return int(self.dones.shape[0])

    @property
    def length(self) -> int:
        return int(self.dones.shape[1])

    @property
    def final_obs(self) -> NDArray[np.float32]:
        """float32 [B, obs_dim]: each path's last observation."""
        return self.next_obs[:, -1]


class _Stepper(Protocol):
    def start(self) -> tuple[NDArray[np.float32], NDArray[np.float64]]: ...

    def step(self, actions: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float64]]: ...

    def finish(self) -> None: ...

    def close(self) -> None: ...


def _reset_all(envs: Sequence[gymnasium.Env[Any, Any]]) -> None:
    for env in envs:
        env.reset()


class _BatchStepper:
    """The envs' physics copied into one ``mujoco.batch.Batch`` and stepped in C on ``threads`` threads."""

    def __init__(self, envs: Sequence[gymnasium.Env[Any, Any]], kernel: D4RLFrameEnv, threads: int) -> None:
        from mujoco import batch as mj_batch

        self.envs = envs
        self.kernel = kernel
        self.spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self.batch = mj_batch.Batch(kernel.model, len(envs), nthread=threads)
        self.qpos = self.batch.bind("qpos")
        self.qvel = self.batch.bind("qvel")
        self.ctrl = self.batch.bind("ctrl")

    def _raw(self, b: int) -> D4RLFrameEnv:
        return self.envs[b].unwrapped  # type: ignore[return-value]

    def start(self) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        _reset_all(self.envs)
        for b in range(len(self.envs)):
            env = self._raw(b)
            mujoco.mj_getState(env.model, env.data, self.batch.state[b], self.spec)
        return self.kernel.observe(self.qpos, self.qvel), self.kernel.xy(self.qpos)

    def step(self, actions: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        kernel = self.kernel
        ctrl = kernel.controls(actions.astype(np.float64))
        if kernel.qvel_limit is not None:
            np.clip(self.qvel, -kernel.qvel_limit, kernel.qvel_limit, out=self.qvel)
        self.ctrl[...] = ctrl
        self.batch.step(nstep=kernel.frame_skip)
        return kernel.observe(self.qpos, self.qvel), kernel.xy(self.qpos)

    def finish(self) -> None:
        # Leave every env in its final state, with derived quantities current.
        for b in range(len(self.envs)):
            env = self._raw(b)
            mujoco.mj_setState(env.model, env.data, self.batch.state[b], self.spec)
            mujoco.mj_forward(env.model, env.data)

    def close(self) -> None:
        pass


class _LoopStepper:
    """``mj_step`` on each env's own ``MjData`` from Python."""

    def __init__(self, envs: Sequence[gymnasium.Env[Any, Any]], kernel: D4RLFrameEnv) -> None:
        self.envs = envs
        self.kernel = kernel
        self.raw: list[D4RLFrameEnv] = [env.unwrapped for env in envs]  # type: ignore[misc]
        self.qpos = np.empty((len(envs), kernel.model.nq))
        self.qvel = np.empty((len(envs), kernel.model.nv))

    def _gather(self) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        for b, env in enumerate(self.raw):
            self.qpos[b] = env.data.qpos
            self.qvel[b] = env.data.qvel
        return self.kernel.observe(self.qpos, self.qvel), self.kernel.xy(self.qpos)

    def start(self) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        _reset_all(self.envs)
        return self._gather()

    def step(self, actions: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        kernel = self.kernel
        ctrl = kernel.controls(actions.astype(np.float64))
        limit = kernel.qvel_limit
        for b, env in enumerate(self.raw):
            data = env.data
            if limit is not None:
                np.clip(data.qvel, -limit, limit, out=data.qvel)
            data.ctrl[:] = ctrl[b]
            mujoco.mj_step(env.model, data, nstep=kernel.frame_skip)
        return self._gather()

    def finish(self) -> None:
        pass

    def close(self) -> None:
        pass


class _GymStepper:
    """``env.step`` on every env through its Gymnasium wrapper stack: the reference path."""

    def __init__(self, envs: Sequence[gymnasium.Env[Any, Any]]) -> None:
        self.envs = envs

    def start(self) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        first = [env.reset() for env in self.envs]
        # float32 whatever the env's dtype (the kitchen's pixels are uint8): what the policy and buffer take.
        return np.stack([o for o, _ in first]).astype(np.float32), np.stack([i["xy"] for _, i in first])

    def step(self, actions: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
        results = [env.step(a) for env, a in zip(self.envs, actions)]
        return np.stack([r[0] for r in results]).astype(np.float32), np.stack([r[4]["xy"] for r in results])

    def finish(self) -> None:
        pass

    def close(self) -> None:
        pass


def _registration(env: gymnasium.Env[Any, Any]) -> CoverageInfo | None:
    """The :class:`rsd.envs.registry.CoverageInfo` wrapper of a registered env's stack, or None."""
    while isinstance(env, gymnasium.Wrapper):
        if isinstance(env, CoverageInfo):
            return env
        env = env.env
    return None


def _has_mujoco_batch() -> bool:
    try:
        from mujoco import batch  # noqa: F401
    except ImportError:
        return False
    return True


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask where the OS has one, else all of them)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def default_threads(env_name: str, num_envs: int = 16) -> int:
    """MuJoCo threads for the ``batch`` backend: 1 for the point maze (a step is ~µs, threads cost more); for
    the other envs one per env up to the cores this process may use (2 threads measured faster than 1 for
    the ants on 2 cores, ``benches/python/bench_collect.py``, docs/envs.md; more threads on a larger machine are
    what ``benches/gpu_check.py``'s ``collect/threads`` line measures)."""
    if env_name == "pointmaze-large":
        return 1
    return max(1, min(usable_cores(), num_envs))


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads (None: leave as is), then restore the old count."""
    previous = torch.get_num_threads()
    if n is None or n == previous:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _seeds(seed: int, n: int) -> list[int]:
    """Independent per-env seeds from one seed."""
    return [int(s.generate_state(1, np.uint32)[0]) for s in np.random.SeedSequence(seed).spawn(n)]


class Collector:
    """Steps B envs of one kind in lockstep with a batched policy; see the module docstring.

    Args:
        envs: B envs from :func:`rsd.envs.make_env`, all the same env (one MuJoCo model).
        max_episode_steps: T, the length of every path; by default the envs' time limit.
        backend: ``"auto"``, ``"batch"``, ``"loop"`` or ``"gym"`` (module docstring); all give the same paths.
        threads: MuJoCo threads of the ``batch`` backend; by default :func:`default_threads`.
        device: where the policy's inputs are put.
        policy_threads: torch intra-op threads while collecting (restored after), None to leave them.
    """

    def __init__(self, envs: Sequence[gymnasium.Env[Any, Any]], *, max_episode_steps: int | None = None,
                 backend: Backend = "auto", threads: int | None = None,
                 device: torch.device | str = "cpu", policy_threads: int | None = 1) -> None:
        if len(envs) == 0:
            raise ValueError("envs must not be empty")
        raw = [env.unwrapped for env in envs]
        registered = [_registration(env) for env in envs]
        if all(r is not None for r in registered):  # registered envs: stepped through Gymnasium
            names = {r.rsd_spec.name for r in registered if r is not None}
            kernel: D4RLFrameEnv | None = None
        elif all(isinstance(env, D4RLFrameEnv) for env in raw):
            names = {env.name for env in raw}  # type: ignore[attr-defined]
            kernel = raw[0]  # type: ignore[assignment]
        else:
            raise ValueError("envs must be rsd envs (built with rsd.envs.make_env)")
        if len(names) != 1:
            raise ValueError(f"envs must all be the same env, got {sorted(names)}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.envs = list(envs)
        #: The built-in env whose step kernel the batched backends use; None for a registered env.
        self.kernel = kernel
        self.env_name: str = names.pop()
        self.max_episode_steps = self._episode_steps(max_episode_steps)
        self.device = torch.device(device)
        self.backend = backend
        self.threads = default_threads(self.env_name, len(self.envs)) if threads is None else threads
        if self.threads < 1:
            raise ValueError(f"threads must be at least 1, got {self.threads}")
        if policy_threads is not None and policy_threads < 1:
            raise ValueError(f"policy_threads must be at least 1 or None, got {policy_threads}")
        # A [16, obs] batch through a small MLP is too little work to split: on 2 busy cores two torch
        # threads made each call ~8x slower (0.42 s vs 0.05 s per 300 calls) and starved MuJoCo's threads.
        self.policy_threads = policy_threads
        self._stepper = self._make_stepper()

    @classmethod
    def make(cls, env_name: str, num_envs: int, *, seed: int = 0,
             max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS, backend: Backend = "auto",
             threads: int | None = None, device: torch.device | str = "cpu",
             policy_threads: int | None = 1, obs_type: str = "state", frame_stack: int = 3,
             kitchen_control: str = "") -> Collector:
        """``num_envs`` envs ``env_name``, seeded with independent streams spawned from ``seed``
        (``obs_type`` / ``frame_stack`` / ``kitchen_control``: as :func:`rsd.envs.make_env`)."""
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        envs = [make_env(env_name, seed=s, max_episode_steps=max_episode_steps, obs_type=obs_type,
                         frame_stack=frame_stack, kitchen_control=kitchen_control) for s in _seeds(seed, num_envs)]
        return cls(envs, max_episode_steps=max_episode_steps, backend=backend, threads=threads, device=device,
                   policy_threads=policy_threads)

    def _episode_steps(self, max_episode_steps: int | None) -> int:
        if max_episode_steps is None:
            spec = self.envs[0].spec
            max_episode_steps = spec.max_episode_steps if spec is not None else None
        if max_episode_steps is None:
            return DEFAULT_MAX_EPISODE_STEPS
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int) or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be a positive int, got {max_episode_steps!r}")
        return max_episode_steps

    def _make_stepper(self) -> _Stepper:
        if self.kernel is None or not self.kernel.batch_kernel:
            if self.backend not in ("auto", "gym"):
                raise ValueError(f"env {self.env_name!r} is stepped through Gymnasium only; use backend 'gym' or 'auto'")
            self.backend = "gym"
        if self.backend == "auto":
            self.backend = "batch" if _has_mujoco_batch() else "loop"
        if self.backend == "gym":
            return _GymStepper(self.envs)
        if self.backend == "batch":
            assert self.kernel is not None  # registered envs were sent to the gym backend above
            try:
                return _BatchStepper(self.envs, self.kernel, self.threads)
            except ImportError as err:  # MuJoCo < 4 has no mujoco.batch
                raise ValueError("backend 'batch' needs mujoco >= 4.0; use backend='loop'") from err
        assert self.kernel is not None
        return _LoopStepper(self.envs, self.kernel)

    @property
    def num_envs(self) -> int:
        return len(self.envs)

    @property
    def obs_dim(self) -> int:
        return int(self.envs[0].observation_space.shape[0])  # type: ignore[index]

    @property
    def action_dim(self) -> int:
        return int(self.envs[0].action_space.shape[0])  # type: ignore[index]

    def _skills(self, skills: ArrayLike | torch.Tensor) -> NDArray[np.float32]:
        if isinstance(skills, torch.Tensor):
            skills = skills.detach().cpu().numpy()
        try:
            z = np.asarray(skills, dtype=np.float32)
        except (TypeError, ValueError) as err:
            raise ValueError(f"skills must be a float array of shape [{self.num_envs}, d]: {err}") from None
        if z.ndim != 2 or z.shape[0] != self.num_envs:
            raise ValueError(f"skills must have shape [{self.num_envs}, d], got {z.shape}")
        if not np.all(np.isfinite(z)):
            raise ValueError("skills must be finite")
        return z

    def _act(self, policy: Policy, obs: NDArray[np.float32], skills: torch.Tensor, deterministic: bool,
             step: int) -> NDArray[np.float32]:
        out = policy(torch.from_numpy(obs).to(self.device), skills, deterministic)
        if not isinstance(out, torch.Tensor):
            raise TypeError(f"policy must return a torch.Tensor, got {type(out).__name__}")
        expected = (self.num_envs, self.action_dim)
        if tuple(out.shape) != expected:
            raise ValueError(f"policy returned actions of shape {tuple(out.shape)}, expected {expected}")
        actions = out.detach().to("cpu", torch.float32).numpy()
        if not np.all(np.isfinite(actions)):
            raise ValueError(f"policy returned non-finite actions at step {step}")
        return actions

    def collect(self, policy: Policy, skills: ArrayLike | torch.Tensor, *, deterministic: bool = False) -> Paths:
        """Reset every env, run one path of ``max_episode_steps`` per env with skill ``skills[b]``."""
        z = self._skills(skills)
        b, t, a = self.num_envs, self.max_episode_steps, self.action_dim
        obs = np.empty((b, t + 1, self.obs_dim), dtype=np.float32)
        actions = np.empty((b, t, a), dtype=np.float32)
        xy = np.empty((b, t + 1, 2), dtype=np.float64)
        skills_t = torch.from_numpy(z).to(self.device)
        current, xy[:, 0] = self._stepper.start()
        obs[:, 0] = current
        with torch_threads(self.policy_threads), torch.inference_mode():
            for k in range(t):
                actions[:, k] = self._act(policy, current, skills_t, bool(deterministic), k)
                current, xy[:, k + 1] = self._stepper.step(actions[:, k])
                obs[:, k + 1] = current
        self._stepper.finish()
        dones = np.zeros((b, t), dtype=np.float32)
        dones[:, -1] = 1.0
        return Paths(
            obs=obs[:, :-1].copy(),
            next_obs=obs[:, 1:].copy(),
            actions=actions,
            skills=np.repeat(z[:, None, :], t, axis=1),
            dones=dones,
            xy=xy,
        )

    def close(self) -> None:
        self._stepper.close()
        for env in self.envs:
            env.close()

    def __enter__(self) -> Collector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
