"""RSD's skill generator for discrete (one-hot) skills, as the authors' ``iod/RSD.py`` runs it when
``--discrete 1`` (the paper's kitchen experiment; docs/reference.md §9.4).

The generator is a softmax over the d skills whose logits are ``tanh(θ)`` (the authors feed a constant zero
token to their Gaussian policy and use its tanh-squashed mean as the logits, which leaves a learned vector).
Every ``stage_repeat`` epochs after the buffer is ready a stage ends:

1. θ is reset to 0 (uniform skills) with a fresh Adam (lr ``gen_lr``);
2. ``gen_steps`` REINFORCE steps: B one-hot skills drawn from the softmax, the loss
   ``−mean(log p(z) · (R̂(z) + V̂(z)))`` with the regret ``R = V_now − V_last`` and the value ``V_now`` at the
   start state, each standardised over the B draws ((x − mean)/(std + 1e-6)), global-norm clip ``gen_grad_clip``;
3. the trainer snapshots its agent (``stage_ended``), the "last" agent of the next stage's regret.

Every epoch's B collection skills are drawn from the softmax; before the buffer is ready they are uniform.
There is no population window in the discrete case.
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from rsd.methods.generator import (
    INFO_KEYS,
    REGRET_STD_EPS,
    SkillGenerator,
    SkillSelection,
)

STATE_FORMAT = "rsd.DiscreteSkillGenerator"
STATE_VERSION = 1

#: (R, V) = regret and value of each skill row at the start state.
RegretValueFn = Any


def _standardised(x: Tensor) -> Tensor:
    return (x - x.mean()) / (x.std() + REGRET_STD_EPS)


class DiscreteSkillGenerator:
    """The softmax skill generator of discrete RSD; the interface is :class:`rsd.methods.generator.SkillGenerator`'s,
    with ``regret(z) -> (R, V)`` (rsd.training.skill_source.DiscreteRegretSkills passes both)."""

    def __init__(self, cfg: Any, skill_dim: int, seed: int, device: torch.device | str) -> None:
        if isinstance(skill_dim, bool) or not isinstance(skill_dim, (int, np.integer)) or skill_dim < 2:
            raise ValueError(f"skill_dim must be an int >= 2 for one-hot skills, got {skill_dim!r}")
        self.skill_dim = int(skill_dim)
        self.device = torch.device(device)
        self.batch = int(cfg.trajectories_per_epoch)
        self.stage_length = int(cfg.stage_repeat)
        self.steps = int(cfg.gen_steps)
        self.lr = float(cfg.gen_lr)
        self.grad_clip = float(cfg.gen_grad_clip)
        self._rng = np.random.default_rng(int(seed))
        self._theta = torch.zeros(self.skill_dim, dtype=torch.float32, device=self.device, requires_grad=True)
        self._optimizer = torch.optim.Adam([self._theta], lr=self.lr)
        self._stage_epoch = 0
        self._num_boundaries = 0

    # ---- read-only views ------------------------------------------------------------------

    stage_epoch = SkillGenerator.stage_epoch
    num_boundaries = SkillGenerator.num_boundaries

    def probabilities(self) -> np.ndarray:
        """The current softmax over the d skills."""
        with torch.no_grad():
            p = F.softmax(torch.tanh(self._theta).double(), dim=-1).cpu().numpy()
        return p / p.sum()  # exactly normalised in float64, as numpy's choice() requires

    def population_members(self) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        return []  # no population window for discrete skills

    def population_weights(self) -> np.ndarray:
        """The skill probabilities (what the diagnostics' evenness measures against uniform)."""
        return self.probabilities()

    # ---- the epoch hooks ------------------------------------------------------------------

    def select_skills(self, buffer_ready: bool, regret: RegretValueFn | None) -> SkillSelection:
        info = dict.fromkeys(INFO_KEYS, math.nan)
        info["stage_boundary"] = 0.0
        if not buffer_ready:
            skills = self._one_hot(self._rng.integers(0, self.skill_dim, size=self.batch))
        else:
            if self._stage_epoch >= self.stage_length:
                if regret is None:
                    raise ValueError("select_skills needs a regret function at a stage boundary")
                info.update(self._stage_boundary(regret))
            skills = self._one_hot(self._draw(self.batch))
            self._stage_epoch += 1
        p = self.probabilities()
        info["population_size"] = float(self.skill_dim)
        info["population_entropy"] = float(-(p * np.log(p)).sum())
        return SkillSelection(skills, info, stage_ended=info["stage_boundary"] == 1.0)

    def record_final_states(self, psi_final: np.ndarray) -> None:
        """Nothing to record: the discrete generator has no seen-state term."""

    # ---- internals --------------------------------------------------------------------------

    def _one_hot(self, index: np.ndarray) -> np.ndarray:
        return np.eye(self.skill_dim, dtype=np.float32)[index]

    def _draw(self, n: int) -> np.ndarray:
        return self._rng.choice(self.skill_dim, size=n, p=self.probabilities())

    def _stage_boundary(self, regret: RegretValueFn) -> dict[str, float]:
        with torch.no_grad():
            self._theta.zero_()
        self._theta.grad = None
        self._optimizer = torch.optim.Adam([self._theta], lr=self.lr)
        losses, regrets, spreads, values = [], [], [], []
        for _ in range(self.steps):
            log_p = F.log_softmax(torch.tanh(self._theta), dim=-1)
            index = torch.as_tensor(self._rng.choice(self.skill_dim, size=self.batch, p=self.probabilities()),
                                    device=self.device)
            z = F.one_hot(index, self.skill_dim).float()
            with torch.no_grad():
                r, v = regret(z)
            r = torch.as_tensor(r, dtype=torch.float32, device=self.device).reshape(-1)
            v = torch.as_tensor(v, dtype=torch.float32, device=self.device).reshape(-1)
            if r.numel() != self.batch or v.numel() != self.batch:
                raise ValueError(f"regret(z) must return {self.batch} regrets and values for {self.batch} skills")
            if not bool(torch.isfinite(r).all() and torch.isfinite(v).all()):
                raise ValueError("regret(z) returned non-finite values")
            loss = -(log_p[index] * (_standardised(r) + _standardised(v))).mean()
            self._optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if self.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_([self._theta], self.grad_clip)
            self._optimizer.step()
            losses.append(float(loss.detach()))
            regrets.append(float(r.mean()))
            spreads.append(float(r.std()))
            values.append(float(v.mean()))
        self._stage_epoch = 0
        self._num_boundaries += 1
        return {"stage_boundary": 1.0, "gen_loss": float(np.mean(losses)), "regret_mean": float(np.mean(regrets)),
                "regret_std": float(np.mean(spreads)),
                "gen_value": float(np.mean(values)), "gen_entropy": float(-(self.probabilities()
                                                                            * np.log(self.probabilities())).sum())}

    # ---- checkpoints ------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        optimizer_state = copy.deepcopy(self._optimizer.state_dict())
        for param_state in optimizer_state["state"].values():
            for key, value in param_state.items():
                if isinstance(value, Tensor):
                    param_state[key] = value.detach().cpu()
        return {"format": STATE_FORMAT, "version": STATE_VERSION, "skill_dim": self.skill_dim,
                "theta": self._theta.detach().cpu().clone(), "optimizer": optimizer_state,
                "stage_epoch": self._stage_epoch, "num_boundaries": self._num_boundaries,
                "rng": self._rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        try:
            if state.get("format") != STATE_FORMAT or state.get("version") != STATE_VERSION:
                raise ValueError(f"not a {STATE_FORMAT} v{STATE_VERSION} state (format={state.get('format')!r})")
            if state["skill_dim"] != self.skill_dim:
                raise ValueError(f"state skill_dim {state['skill_dim']} != {self.skill_dim}")
            theta = torch.as_tensor(state["theta"], dtype=torch.float32)
            if theta.shape != (self.skill_dim,):
                raise ValueError(f"state 'theta' must have shape ({self.skill_dim},)")
            with torch.no_grad():
                self._theta.copy_(theta.to(self.device))
            self._optimizer = torch.optim.Adam([self._theta], lr=self.lr)
            self._optimizer.load_state_dict(state["optimizer"])
            self._stage_epoch, self._num_boundaries = int(state["stage_epoch"]), int(state["num_boundaries"])
            self._rng.bit_generator.state = state["rng"]
        except (KeyError, TypeError) as err:
            raise ValueError(f"bad DiscreteSkillGenerator state: {err!r}") from err
