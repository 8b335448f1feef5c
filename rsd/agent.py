"""A trained agent, from one builder: the networks a run trains and the object a user acts with.

    agent = rsd.load("runs/pointmaze-large__rsd__0__20260101-120000")   # newest valid checkpoint
    z = agent.sample_skills(1, seed=0)[0]                               # a skill from P_z (RSD) or the prior
    action = agent.act(obs, z)                                          # numpy in, numpy out

:func:`build_agent` makes the method (its representation and dual), the SAC agent and, for RSD, the skill
generator for a configuration; the trainer and :func:`load` both call it, so a checkpoint always meets the
networks it was written from. :func:`load` reads only a checkpoint's ``state.pt`` (never its replay buffer).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rsd.config import TrainConfig
from rsd.methods.population import population_of, sample_population
from rsd.seeds import GENERATOR_STREAM, stream_seed
from rsd.storage.checkpoint import (
    CheckpointError,
    checkpoint_epoch,
    checkpoint_name,
    latest_valid_checkpoint,
    list_checkpoints,
    load_checkpoint,
)
from rsd.storage.runlog import RunDir


def build_agent(cfg: TrainConfig, obs_dim: int, action_dim: int, device: torch.device | str) -> tuple[Any, Any, Any]:
    """(method, SAC agent, skill generator or None) for a resolved ``cfg``, initialised from torch's RNG.

    Built in this order (the method's networks, then SAC's, then the generator), which fixes what each
    draws from torch's RNG: a run's initial weights depend on it.
    """
    from rsd.methods import make_method
    from rsd.methods.discrete_generator import DiscreteSkillGenerator
    from rsd.methods.generator import SkillGenerator
    from rsd.nets import compile_networks
    from rsd.sac import SAC

    device = torch.device(device)
    method = make_method(cfg.method, cfg, obs_dim, action_dim, cfg.skill_dim, device)
    sac = SAC(cfg, obs_dim, cfg.skill_dim, action_dim, device)
    generator: Any = None
    if cfg.method == "rsd":
        kind = DiscreteSkillGenerator if cfg.skill_type == "discrete" else SkillGenerator
        generator = kind(cfg, cfg.skill_dim, stream_seed(cfg.seed, GENERATOR_STREAM), device)
    compile_networks([*method.modules.values(), sac.policy, sac.q, sac.q_target], cfg.compile_mode)
    return method, sac, generator


def find_checkpoint(run: RunDir, epoch: int | None) -> Path:
    """Checkpoint ``epoch`` of ``run`` (the newest valid one when None), with a message listing what exists."""
    available = list_checkpoints(run.path)
    if epoch is None:
        found, reasons = latest_valid_checkpoint(run.path, run.config_hash, expected_config=run.config)
        for reason in reasons:
            print(reason)
        if found is None:
            raise CheckpointError(f"{run.path}: no valid checkpoint"
                                  + ("" if available else " (the run has not written one yet)"))
        return found
    path = run.checkpoints / checkpoint_name(epoch)
    if not path.is_dir():
        have = ", ".join(str(checkpoint_epoch(p)) for p in available) or "none"
        raise CheckpointError(f"{run.path}: no checkpoint at epoch {epoch} (available: {have})")
    return path


class Agent:
    """A trained skill policy with its representation: what :func:`load` returns.

    Observations and skills are numpy arrays (or anything ``np.asarray`` takes), one row or a batch; results are
    float32 numpy arrays of the same leading shape. Bad shapes raise ValueError saying what was expected.
    """

    def __init__(self, run: RunDir, cfg: TrainConfig, checkpoint: Path, state: dict[str, Any],
                 obs_dim: int, action_dim: int) -> None:
        self.run_dir = run.path
        #: the run's configuration (`rsd.config.TrainConfig`)
        self.config = cfg
        self.checkpoint = checkpoint
        self.epoch = int(state["epoch"])
        self.env_steps = int(state["env_steps"])
        self.obs_dim, self.action_dim, self.skill_dim = obs_dim, action_dim, cfg.skill_dim
        self.device = torch.device(cfg.device)
        # Acting and evaluating run eager: compile_mode is for the gradient steps of training.
        self.method, self.sac, self.generator = build_agent(dataclasses.replace(cfg, compile_mode=""), obs_dim,
                                                            action_dim, self.device)
        try:
            self.method.load_state_dict(state["method"])
            self.sac.load_state_dict(state["agent"])
            if self.generator is not None:
                self.generator.load_state_dict(state["generator"])
        except (KeyError, ValueError, RuntimeError) as e:
            raise CheckpointError(f"{checkpoint}: does not match the run's networks ({type(e).__name__}: {e})") from None

    def __repr__(self) -> str:
        return (f"Agent({self.config.method} on {self.config.env}, epoch {self.epoch}, {self.env_steps:,} env steps, "
                f"skill_dim {self.skill_dim}, from {str(self.checkpoint)!r})")

    # ---------------------------------------------------------------- input checks
    def _rows(self, x: Any, width: int, name: str) -> tuple[torch.Tensor, bool]:
        """``x`` as a float32 [N, width] tensor and whether it was a single row."""
        try:
            raw = x if isinstance(x, torch.Tensor) else np.asarray(x)
            if raw.dtype.is_complex if isinstance(raw, torch.Tensor) else np.iscomplexobj(raw):
                raise TypeError(f"got complex values ({raw.dtype}); pass real numbers")
            a = np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else raw, dtype=np.float32)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{name} must be a float array of shape [{width}] or [N, {width}]: {e}") from None
        if a.ndim not in (1, 2) or a.shape[-1] != width:
            raise ValueError(f"{name} must have shape [{width}] or [N, {width}]; got {list(a.shape)}")
        if not np.isfinite(a).all():
            raise ValueError(f"{name} must be finite")
        return torch.as_tensor(a.reshape(-1, width), device=self.device), a.ndim == 1

    def _pair(self, obs: Any, skill: Any, width: int, name: str) -> tuple[torch.Tensor, torch.Tensor, bool]:
        o, single_o = self._rows(obs, self.obs_dim, "obs")
        z, single_z = self._rows(skill, width, name)
        if len(z) == 1 and len(o) > 1:
            z = z.expand(len(o), -1)
        elif len(o) == 1 and len(z) > 1:
            o = o.expand(len(z), -1)
        elif len(o) != len(z):
            raise ValueError(f"obs has {len(o)} rows but {name} has {len(z)}; give one {name} or one per row")
        return o, z, single_o and single_z

    @staticmethod
    def _out(t: torch.Tensor, single: bool) -> np.ndarray:
        a = t.detach().float().cpu().numpy()
        return a[0] if single else a

    # ---------------------------------------------------------------- the API
    @torch.no_grad()
    def act(self, obs: Any, skill: Any, deterministic: bool = True) -> np.ndarray:
        """Actions in [-1, 1] for ``obs`` [obs_dim] or [N, obs_dim] under ``skill`` [skill_dim] (one for all rows)
        or [N, skill_dim]; ``deterministic`` takes the policy's mean action, else a sample."""
        o, z, single = self._pair(obs, skill, self.skill_dim, "skill")
        return self._out(self.sac.act(o, z, deterministic), single)

    @torch.no_grad()
    def represent(self, obs: Any) -> np.ndarray:
        """The learned representation of ``obs``: ψ(φ(s)) for RSD, φ(s) for METRA / LSD, q(z|s)'s mean for DIAYN."""
        o, single = self._rows(obs, self.obs_dim, "obs")
        return self._out(self.method.represent(o), single)

    def sample_skills(self, n: int, seed: int = 0) -> np.ndarray:
        """``n`` skills [n, skill_dim]: from RSD's population P_z (its prior before the first stage), from the
        method's prior for the baselines. The same seed gives the same skills."""
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be a positive int; got {n!r}")
        rng = np.random.default_rng(seed)
        if self.generator is not None and hasattr(self.generator, "probabilities"):  # discrete RSD: its softmax
            index = rng.choice(self.skill_dim, size=int(n), p=self.generator.probabilities())
            return np.eye(self.skill_dim, dtype=np.float32)[index]
        if self.generator is not None:
            _, means, stds, weights = population_of(self.generator, self.skill_dim)
            if len(weights):
                return sample_population(means, stds, weights, int(n), seed)
        return self.method.prior_skills(int(n), rng)

    @torch.no_grad()
    def goal_skill(self, obs: Any, goal_xy: Any, variant: str | None = None) -> np.ndarray:
        """The zero-shot skill that steers from ``obs`` towards ``goal_xy`` (D4RL-frame x, y), as the paper's
        Table 1 evaluation chooses it (docs/evaluation.md). ``variant`` defaults to the method's first:
        ``rsd`` ψ(φ(s_g)); ``metra-d`` / ``lsd-d`` normalize(φ(s_g) − φ(s)), meant to be recomputed every step
        (call it again with the current ``obs``; ``-f`` is the same computed once at the start); ``diayn``
        q(z | s_g); ``dads`` the best of 1,000 candidates for the goal direction."""
        from rsd.evaluation.zeroshot import goal_skills, variants_for

        variants = variants_for(self.config.method)
        variant = variant or variants[0]
        if variant not in variants:
            raise ValueError(f"variant must be one of {', '.join(variants)} for {self.config.method}; got {variant!r}")
        o, g, single = self._pair(obs, goal_xy, 2, "goal_xy")
        return self._out(goal_skills(self.method, variant, o, g, np.random.default_rng(0)), single)


def load(run_dir: str | os.PathLike[str], checkpoint: str | int = "latest", device: str | None = None) -> Agent:
    """The agent of ``run_dir`` at ``checkpoint`` ("latest": the newest valid one, or an epoch number), on
    ``device`` (default: the run's; ``"cpu"`` to act on a machine without its GPU)."""
    from rsd.config import validate_device
    from rsd.envs import action_size, observation_size

    if checkpoint == "latest":
        epoch = None
    elif isinstance(checkpoint, (int, np.integer)) and not isinstance(checkpoint, bool) and checkpoint >= 0:
        epoch = int(checkpoint)
    else:
        raise ValueError(f"checkpoint must be 'latest' or an epoch number >= 0; got {checkpoint!r}")
    run = RunDir.open(run_dir)
    cfg = run.config if device is None else dataclasses.replace(run.config, device=device)
    validate_device(cfg.device)
    path = find_checkpoint(run, epoch)
    # Onto the CPU: the networks copy their tensors onto ``cfg.device``; generator and RNG states stay on the CPU.
    state, _ = load_checkpoint(path, run.config_hash, expected_config=run.config, map_location="cpu",
                               with_replay=False)
    from rsd.envs.registry import import_modules

    import_modules(cfg.env_import)  # a user env: the modules that register it (EnvError naming one that fails)
    obs_dim = observation_size(cfg.env, cfg.obs_type, cfg.frame_stack)
    action_dim = action_size(cfg.env, cfg.kitchen_control)
    return Agent(run, cfg, path, state, obs_dim, action_dim)
