"""RSD's regret-aware skill generator and its population P_z (docs/reference.md §7).

The authors' skill generator ("SZN") is an MLP fed a constant zero input, so only its two output
biases ever learn (docs/reference.md §7.1): it is exactly a pre-tanh mean ``mu`` (init 0) and a log-std ``rho``
(init ``log gen_init_std``) with ``sigma = exp(clamp(rho, log gen_std_min, log gen_std_max))`` and
the distribution ``q = TanhNormal``: ``z = tanh(mu + sigma * eps)``. This module holds those two
vectors, trains them for ``gen_steps`` Adam steps at every stage boundary (docs/reference.md §7.3) and draws
each epoch's skills from the population mixture with greedy weights (docs/reference.md §7.4).

Decisions where the authors' code is silent or would crash (each one is also noted where it is
implemented):

* Greedy mixture weights: a ``max log N_j`` term over an empty final-state list is 0 (the authors'
  code would raise; in their epoch flow neither list is empty when weights are computed).
* Confidence with fewer stored final states N than chunks B: with ``0 < N < B`` every point is its
  own chunk (the chunk-size-1 limit of the chunked max), ``conf_i = min(0, log q(x_i))``; with
  ``N = 0`` the confidence term is dropped from the loss and reported as NaN. (The authors'
  reshape crashes for ``N < B``; their first boundary has 96 points.)
* ``kl_mode="mc"`` uses B window samples per generator step (the batch size of every other term).
* ``explore_type="uniform"`` never has stage boundaries (the authors' uniform branch skips the
  whole generator logic), so it never requests agent snapshots and stores no final states.
* Every random draw (skills, generator noise, pop samples, MC-KL samples) comes from the
  generator's own ``numpy.random.Generator``, so a run continues identically after
  ``load_state_dict`` given the same regret values, on any device.
* Info values that are not computed in an epoch (all ``gen_*``, ``regret_mean``, ``accepted``,
  ``popped`` outside boundaries) are NaN so every epoch reports the same keys. Boundary values
  come from the last generator step (computed before that step's update, like the authors'
  per-step logs). ``population_entropy`` is the Monte-Carlo entropy of the *uniform* mixture
  p(z | P_z) (the paper's definition), with a fixed seed so it is a deterministic function of the
  population.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from rsd._core import Population, SeenBuffer
from rsd.config import CONFIDENCE_MODES, EXPLORE_TYPES, KL_MODES, STAGE_RULES  # noqa: F401 (the generator's switches)
from rsd.config import section as config_section
from rsd.dists import (
    HALF_LOG_2PI,
    normal_log_prob,
    tanh_inverse_and_log_jacobian,
    tanh_normal_log_prob_of_data,
)

RegretFn = Callable[[Tensor], "Tensor | tuple[Tensor, Tensor]"]

REGRET_STD_EPS = 1e-6  # R_hat = (R - mean) / (std + 1e-6), docs/reference.md §7.3 step 4
MC_KL_CLAMP = 1.0 - 1e-6  # window samples are clamped into the open cube q lives on (docs/reference.md §15.5)
SKILL_CLAMP = (-1.0, 1.0)  # skills are ψ-space targets in the cube (docs/reference.md §7.4 step 3)
ENTROPY_SAMPLES = 1000
ENTROPY_SEED = 0
_SEED_BOUND = 2**63

STATE_FORMAT = "rsd.SkillGenerator"
STATE_VERSION = 2
#: Version 1 kept each member's pre-tanh mean beside the population ("generators"); version 2 leaves it to the
#: population (its snapshot's ``generator_means``). Both read.
OLDEST_STATE_VERSION = 1

INFO_KEYS = (
    "stage_boundary",
    "accepted",
    "popped",
    "gen_loss",
    "gen_log_q",
    "gen_entropy",
    "gen_kl",
    "gen_confidence",
    "gen_value",
    "regret_mean",
    "regret_std",
    "population_size",
    "population_entropy",
)


#: Stream of the diagnostic's own skill draws (``regret_coverage_corr``), apart from the generator's.
DIAGNOSTIC_SEED_OFFSET = 0x5EED_D1A6


def rank_correlation(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's ρ (ties get their average rank); NaN for fewer than 3 points or a constant side."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if len(x) != len(y):
        raise ValueError(f"x and y must have the same length, got {len(x)} and {len(y)}")
    if len(x) < 3:
        return math.nan

    def ranks(v: np.ndarray) -> np.ndarray:
        values, inverse, counts = np.unique(v, return_inverse=True, return_counts=True)
        ends = np.cumsum(counts)
        return ((ends - counts + ends - 1) / 2.0)[inverse]

    rx, ry = ranks(x), ranks(y)
    if rx.std() == 0 or ry.std() == 0:
        return math.nan
    return float(np.corrcoef(rx, ry)[0, 1])


# ----------------------------------------------------------------------------------------------
# Densities (pure functions of tensors; exposed for the tests and for diagnostics)
# ----------------------------------------------------------------------------------------------


def mixture_log_prob(z: Tensor, means: Tensor, stds: Tensor) -> Tensor:
    """log p_win(z) of the uniform mixture of Normal(means[j], stds[j]) components, ``[N]``.

    ``z [N, d]``, ``means/stds [K, d]``; differentiable in ``z`` (the authors' MixtureSameFamily
    with uniform Categorical probs, docs/reference.md §7.2).
    """
    component = normal_log_prob(z[:, None, :], means[None, :, :], stds[None, :, :])
    return torch.logsumexp(component, dim=1) - math.log(means.shape[0])


def kl_surrogate(z: Tensor, log_q: Tensor, means: Tensor, stds: Tensor) -> Tensor:
    """The authors' per-sample "KL" term ``p_win(z) (log p_win(z) - log q(z))``, ``[N]`` (docs/reference.md §7.3).

    Not a KL estimator (docs/reference.md §15.5) but what the code optimises; ``log_q`` is q at ``z.detach()``.
    """
    log_p = mixture_log_prob(z, means, stds)
    return torch.exp(log_p) * (log_p - log_q)


def confidence_terms(log_q_points: Tensor, chunks: int, mode: str) -> Tensor:
    """``conf_i = min(0, max_{x ∈ chunk i} log q(x))`` for the stored final states (docs/reference.md §7.3).

    ``mode="chunked"``: the authors' reshape/re-view — the first ``(N // chunks) * chunks`` points
    in insertion order split into ``chunks`` contiguous chunks, one value per chunk. If
    ``0 < N < chunks`` each point is its own chunk (our fallback; the authors' code crashes).
    ``mode="global"``: one max over all N points (the paper's d_φ). Empty input gives an empty
    result (the caller drops the term). The gradient flows through log q at the maximising points.
    """
    n = log_q_points.shape[0]
    if n == 0:
        return log_q_points.new_zeros(0)
    if mode == "global":
        return log_q_points.max().clamp(max=0.0).reshape(1)
    if n < chunks:
        return log_q_points.clamp(max=0.0)
    usable = (n // chunks) * chunks
    per_chunk = log_q_points[:usable].view(chunks, usable // chunks)
    return per_chunk.max(dim=1).values.clamp(max=0.0)


# ----------------------------------------------------------------------------------------------
# Configuration
# ----------------------------------------------------------------------------------------------



def generator_settings(cfg: Any) -> Any:
    """The generator's view of the training config: its ``generator`` group (each field declared once, in
    rsd.config.TrainConfig, and validated by rsd.config.validate) and ``batch`` = trajectories_per_epoch (B: skills
    per epoch, generator samples per step, chunks)."""
    return config_section(cfg, "generator", batch=int(cfg.trajectories_per_epoch))


# ----------------------------------------------------------------------------------------------
# The generator
# ----------------------------------------------------------------------------------------------


def _with_generator_means(snapshot: dict[str, Any], generators: list[dict[str, Any]]) -> dict[str, Any]:
    """A version-1 population snapshot, which the generator's v1 state paired with a list of each member's
    (id, pre-tanh mean, std), as the version-2 snapshot that holds the pre-tanh means itself."""
    if not isinstance(snapshot, dict) or snapshot.get("version") != 1:
        raise ValueError("a v1 generator state holds a version-1 population snapshot")
    by_id = {int(g["id"]): g for g in generators}
    ids = [int(i) for i in snapshot["ids"]]
    if sorted(by_id) != sorted(ids):
        raise ValueError("state 'generators' ids do not match the population ids")
    for i, std in zip(ids, snapshot["stds"], strict=True):  # v1 kept σ twice: they must agree
        if [float(x) for x in by_id[i]["sigma"]] != [float(x) for x in std]:
            raise ValueError(f"state 'generators': member {i}'s sigma differs from the population's std")
    return {**snapshot, "version": 2, "generator_means": [[float(x) for x in by_id[i]["mu"]] for i in ids]}


def _nan_info() -> dict[str, float]:
    info = dict.fromkeys(INFO_KEYS, math.nan)
    info["stage_boundary"] = 0.0
    return info


def _as_points(points: Any, dim: int, name: str) -> np.ndarray:
    if isinstance(points, Tensor):
        points = points.detach().cpu().numpy()
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != dim:
        raise ValueError(f"{name} must have shape [N, {dim}], got {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name} must be finite")
    return np.ascontiguousarray(array)


@dataclass
class _StepStats:
    loss: float
    log_q: float
    entropy: float
    kl: float
    confidence: float
    value: float
    regret: float
    regret_std: float


class SkillSelection(NamedTuple):
    """What :meth:`SkillGenerator.select_skills` chose for one epoch."""

    skills: np.ndarray  # float32 [B, d]
    info: dict[str, float]  # metrics (docs/reference.md §7.7); NaN where not computed this epoch
    stage_ended: bool  # a stage boundary happened this epoch: the trainer snapshots its agent


class SkillGenerator:
    """RSD's skill generator q_θ = TanhNormal(mu, sigma) plus the population window P_z.

    Once per epoch, before rollouts, the trainer calls :meth:`select_skills`; after rollouts it
    passes the ψ of each path's last observation to :meth:`record_final_states`. When the returned
    selection has ``stage_ended`` the run's skill source (rsd.training.skill_source.ContinuousRegretSkills)
    snapshots its agent (π, Q1, Q2, log α) as the "previous-stage" agent for the regret V_current − V_last
    (docs/reference.md §7.3 step 6).
    """

    def __init__(self, cfg: Any, skill_dim: int, seed: int, device: torch.device | str) -> None:
        if isinstance(skill_dim, bool) or not isinstance(skill_dim, (int, np.integer)) or skill_dim < 1:
            raise ValueError(f"skill_dim must be an int >= 1, got {skill_dim!r}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be an int >= 0, got {seed!r}")
        self.settings = generator_settings(cfg)
        self.skill_dim = int(skill_dim)
        self.device = torch.device(device)
        self._rng = np.random.default_rng(int(seed))
        self._log_std_min = math.log(self.settings.gen_std_min)
        self._log_std_max = math.log(self.settings.gen_std_max)

        self._mu = torch.zeros(self.skill_dim, dtype=torch.float32, device=self.device, requires_grad=True)
        self._rho = torch.full(
            (self.skill_dim,),
            math.log(self.settings.gen_init_std),
            dtype=torch.float32,
            device=self.device,
            requires_grad=True,
        )
        self._optimizer = self._new_optimizer()

        s = self.settings
        # Each member is the component Normal(tanh mu, sigma) of its TanhNormal(mu, sigma) generator; the
        # population keeps mu with it (generator_means), so a member's add, removal and checkpoint are one step.
        self._population = Population(self.skill_dim, s.population_size, s.dedup_threshold, s.min_weight_factor)
        # σ of the initial ρ, computed on the CPU (the same float32 arithmetic as _sigma, without reading the
        # device back: construction needs no data from the training device).
        initial_rho = torch.full((self.skill_dim,), math.log(self.settings.gen_init_std), dtype=torch.float32)
        initial_sigma = torch.exp(torch.clamp(initial_rho, self._log_std_min, self._log_std_max)).double().numpy()
        self._add_member(np.zeros(self.skill_dim), initial_sigma)

        self._new_trial = SeenBuffer(self.skill_dim)
        self._last_trial = SeenBuffer(self.skill_dim)
        self._stage_states: list[np.ndarray] = []  # SfReprBuffer: final ψ's of the current stage
        self._stage_epoch = 0  # n (NumSampleTimes): ready epochs since the last boundary
        self._num_boundaries = 0
        # The regret/coverage diagnostic: each member's regret measured at the last boundary, and the new
        # training cells its skills added since (trajectories, cells). Its draws come from its own stream
        # and it runs the regret inside a forked torch RNG, so it never changes what RSD does.
        self._diag_torch = torch.Generator(device="cpu").manual_seed(int(seed) ^ DIAGNOSTIC_SEED_OFFSET)
        self._member_regret: dict[int, float] = {}
        self._member_cells: dict[int, list[float]] = {}
        self._last_from_population = False

    # ---- read-only views ------------------------------------------------------------------

    @property
    def stage_epoch(self) -> int:
        """Ready epochs since the last stage boundary (the authors' NumSampleTimes)."""
        return self._stage_epoch

    @property
    def stage_length(self) -> int:
        """Epochs per stage under the current rule: stage_repeat·|P_z| or fixed_stage_epochs."""
        if self.settings.stage_rule == "fixed":
            return self.settings.fixed_stage_epochs
        return self.settings.stage_repeat * len(self._population)

    @property
    def num_boundaries(self) -> int:
        """Stage boundaries (generator trainings) so far."""
        return self._num_boundaries

    def generator_params(self) -> tuple[Tensor, Tensor]:
        """Detached copies of the current generator's pre-tanh mean and (clamped) std."""
        return self._mu.detach().clone(), self._sigma().detach().clone()

    def population_members(self) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """``(id, pre-tanh mean, mean = tanh(pre-tanh mean), std)`` per member, in row order."""
        p = self._population
        means, stds, mus = p.means(), p.stds(), p.generator_means()
        return [(int(i), mus[row], means[row], stds[row]) for row, i in enumerate(p.ids())]

    def population_weights(self) -> np.ndarray:
        """The mixture weights the last skills were drawn with (aligned with population_members)."""
        return self._population.weights()

    # ---- the epoch hooks ------------------------------------------------------------------

    def select_skills(self, buffer_ready: bool, regret: RegretFn | None) -> SkillSelection:
        """This epoch's B skills, float32 ``[B, d]``, the info dict (docs/reference.md §7.7) and whether a stage
        ended (the trainer then snapshots its agent).

        ``regret(z [B, d]) -> R [B]`` (or ``(R, V)``, then ``gen_value`` = mean V) is only called at
        stage boundaries; it must not need gradients.
        """
        info = _nan_info()
        s = self.settings
        self._last_from_population = False
        if not buffer_ready:
            skills = self._unit_skills()
        elif s.explore_type == "uniform":
            skills = self._rng.uniform(-1.0, 1.0, (s.batch, self.skill_dim)).astype(np.float32)
        else:
            # `>=` rather than the authors' `==`: identical in every reachable state, and it can't
            # skip a boundary forever if the counter were ever past the target.
            if self._stage_epoch >= self.stage_length:
                if regret is None:
                    raise ValueError("select_skills needs a regret function at a stage boundary")
                info.update(self._stage_boundary(regret))
            info["population_entropy"] = self._uniform_population_entropy()
            skills = self._sample_population()
            self._mix_in_uniform(skills)
            self._last_from_population = True
            self._stage_epoch += 1
            if not self._stage_states:  # a boundary just cleared it (docs/reference.md §7.4 step 4)
                self._last_trial.clear()
        info["population_size"] = float(len(self._population))
        if math.isnan(info["population_entropy"]):
            info["population_entropy"] = self._uniform_population_entropy()
        return SkillSelection(skills, info, stage_ended=info["stage_boundary"] == 1.0)

    def record_final_states(self, psi_final: np.ndarray) -> None:
        """ψ of each path's last observation, ``[B, d]``, after this epoch's rollouts (docs/reference.md §7.5).

        last_trial ← last_trial ∪ new_trial; new_trial ← psi_final; psi_final is appended to the
        stage's final-state buffer. With ``explore_type="uniform"`` nothing reads these, so
        nothing is stored.
        """
        points = _as_points(psi_final, self.skill_dim, "psi_final")
        if self.settings.explore_type == "uniform":
            return
        if len(self._new_trial):
            self._last_trial.extend(self._new_trial.points())
        self._new_trial.clear()
        self._new_trial.extend(points)
        self._stage_states.append(points)

    # ---- generator ------------------------------------------------------------------------

    def _sigma(self) -> Tensor:
        # torch.clamp has zero gradient outside the range, like garage's std clamp (docs/reference.md §7.1).
        return torch.exp(torch.clamp(self._rho, self._log_std_min, self._log_std_max))

    def _new_optimizer(self) -> torch.optim.Adam:
        return torch.optim.Adam([self._mu, self._rho], lr=self.settings.gen_lr)

    def _reset_generator(self) -> None:
        """Back to the untrained generator (μ=0, σ=gen_init_std) with a fresh Adam (docs/reference.md §7.1)."""
        with torch.no_grad():
            self._mu.zero_()
            self._rho.fill_(math.log(self.settings.gen_init_std))
        self._mu.grad = None
        self._rho.grad = None
        self._optimizer = self._new_optimizer()

    def _noise(self, rows: int) -> Tensor:
        eps = self._rng.standard_normal((rows, self.skill_dim))
        return torch.as_tensor(eps, dtype=torch.float32, device=self.device)

    def _call_regret(self, regret: RegretFn, z: Tensor) -> tuple[Tensor, Tensor | None]:
        with torch.no_grad():
            out = regret(z)
        value = None
        if isinstance(out, (tuple, list)):
            out, value = out[0], out[1]
            value = torch.as_tensor(value).detach().to(device=self.device, dtype=torch.float32).reshape(-1)
        r = torch.as_tensor(out).detach().to(device=self.device, dtype=torch.float32).reshape(-1)
        if r.numel() != z.shape[0]:
            raise ValueError(
                f"regret(z) must return {z.shape[0]} values for z of shape {tuple(z.shape)}, "
                f"got {r.numel()}"
            )
        if not bool(torch.isfinite(r).all()):
            raise ValueError("regret(z) returned non-finite values")
        return r, value

    # ---- population -----------------------------------------------------------------------

    def _add_member(self, mu: np.ndarray, sigma: np.ndarray) -> int | None:
        """Insert TanhNormal(mu, sigma)'s component Normal(tanh mu, sigma); None if a duplicate."""
        mu = np.asarray(mu, dtype=np.float64)
        sigma = np.asarray(sigma, dtype=np.float64)
        return self._population.add(np.tanh(mu), sigma, generator_mean=mu)

    def _window_tensors(self) -> tuple[Tensor, Tensor]:
        means = torch.as_tensor(self._population.means(), dtype=torch.float32, device=self.device)
        stds = torch.as_tensor(self._population.stds(), dtype=torch.float32, device=self.device)
        return means, stds

    def _uniform_population_entropy(self) -> float:
        # A read-only query: measuring leaves the weights the next draw (and the evaluation) reads as they are.
        return float(self._population.uniform_entropy(ENTROPY_SAMPLES, ENTROPY_SEED))

    def _greedy_scores(self) -> np.ndarray:
        """w_j = max_{new_trial} log N_j − max_{last_trial} log N_j; an empty list's term is 0."""
        means, stds = self._population.means(), self._population.stds()

        def best(buffer: SeenBuffer) -> np.ndarray:
            if len(buffer) == 0:
                return np.zeros(len(means))
            return buffer.max_log_prob(means, stds)

        return best(self._new_trial) - best(self._last_trial)

    def _sample_population(self) -> np.ndarray:
        self._population.set_weights_from_scores(self._greedy_scores())
        seed = int(self._rng.integers(0, _SEED_BOUND))
        return self._population.sample(self.settings.batch, seed, SKILL_CLAMP).astype(np.float32)

    @property
    def uniform_rows(self) -> int:
        """How many of an epoch's B population skills explore_uniform_fraction replaces (the last rows)."""
        return int(round(self.settings.explore_uniform_fraction * self.settings.batch))

    def _mix_in_uniform(self, skills: np.ndarray) -> None:
        """Replace the last :attr:`uniform_rows` skills by U[-1,1]^d draws, in place. Nothing is drawn when
        there are none, so the fraction 0 leaves the generator's stream as the authors' code has it."""
        k = self.uniform_rows
        if k:
            skills[-k:] = self._rng.uniform(-1.0, 1.0, (k, self.skill_dim)).astype(np.float32)

    def _unit_skills(self) -> np.ndarray:
        g = self._rng.standard_normal((self.settings.batch, self.skill_dim))
        norms = np.maximum(np.linalg.norm(g, axis=1, keepdims=True), np.finfo(np.float64).tiny)
        return (g / norms).astype(np.float32)

    def _pop_lowest_regret(self, regret: RegretFn) -> None:
        """Remove the member whose own TanhNormal generator has the lowest mean regret (B samples)."""
        scores = []
        for mu, sigma in self._member_generators():
            mu_t = torch.as_tensor(mu, dtype=torch.float32, device=self.device)
            sigma_t = torch.as_tensor(sigma, dtype=torch.float32, device=self.device)
            z = torch.tanh(mu_t + sigma_t * self._noise(self.settings.batch))
            r, _ = self._call_regret(regret, z)
            scores.append(float(r.mean()))
        self._population.remove_lowest(np.asarray(scores))

    def _member_generators(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(pre-tanh mean, std) of each member's TanhNormal generator, in row order."""
        return list(zip(self._population.generator_means(), self._population.stds(), strict=True))

    # ---- stage boundary -------------------------------------------------------------------

    def _stage_boundary(self, regret: RegretFn) -> dict[str, float]:
        """docs/reference.md §7.3 steps 1-5 and 7 (step 6, the agent snapshot, is the trainer's)."""
        s = self.settings
        self._stage_epoch = 0
        self._reset_generator()
        popped = 0.0
        if len(self._population) >= s.population_size:
            self._pop_lowest_regret(regret)
            popped = 1.0
        means, stds = self._window_tensors()
        conf_u, conf_log_jacobian = self._confidence_points()

        stats = None
        with torch.enable_grad(), torch.autocast(device_type=self.device.type, enabled=False):
            for step in range(s.gen_steps):
                last = step == s.gen_steps - 1
                stats = self._generator_step(regret, means, stds, conf_u, conf_log_jacobian, last)

        mu = self._mu.detach().cpu().double().numpy()
        sigma = self._sigma().detach().cpu().double().numpy()
        accepted = self._add_member(mu, sigma) is not None
        self._stage_states.clear()
        self._num_boundaries += 1

        info = {"stage_boundary": 1.0, "popped": popped, "accepted": float(accepted)}
        if stats is not None:
            info.update(
                gen_loss=stats.loss,
                gen_log_q=stats.log_q,
                gen_entropy=stats.entropy,
                gen_kl=stats.kl,
                gen_confidence=stats.confidence,
                gen_value=stats.value,
                regret_mean=stats.regret,
                regret_std=stats.regret_std,
            )
        return info

    # ---- the regret/coverage diagnostic -------------------------------------------------------

    def regret_coverage_diagnostic(self, regret: RegretFn) -> float:
        """Called by the trainer at a stage boundary, after :meth:`select_skills` and before it snapshots its
        agent (so ``regret`` is the one the boundary used): Spearman's ρ, over the members of the stage that
        just ended, between each member's regret measured when that stage began and the new training cells per
        trajectory its skills added during it (NaN at the first boundary or with fewer than 3 such members);
        then it measures the regret of the new population's members for the next stage.

        Diagnostic only: its skill draws come from its own stream and the regret runs inside a forked torch
        RNG, so RSD's choices and random streams are the same with or without it."""
        corr = self._regret_coverage_correlation()
        self._measure_member_regrets(regret)
        return corr

    def _measure_member_regrets(self, regret: RegretFn) -> None:
        """Each member's mean regret over B draws of its own generator."""
        self._member_regret, self._member_cells = {}, {}
        devices = [self.device] if self.device.type == "cuda" else []  # the value estimate draws on the device
        with torch.random.fork_rng(devices=devices), torch.no_grad():
            for member_id, (mu, sigma) in zip(self._population.ids(), self._member_generators(), strict=True):
                noise = torch.randn(self.settings.batch, self.skill_dim, generator=self._diag_torch)
                mu_t = torch.as_tensor(mu, dtype=torch.float32)
                sigma_t = torch.as_tensor(sigma, dtype=torch.float32)
                z = torch.tanh(mu_t + sigma_t * noise).to(self.device)
                r, _ = self._call_regret(regret, z)
                self._member_regret[int(member_id)] = float(r.mean())

    def member_of(self, skills: np.ndarray) -> np.ndarray:
        """For each skill, the population member most likely to have drawn it (the largest weight × density
        of its pre-tanh value), as member ids, int64 ``[B]``."""
        edge = 1.0 - 1e-6  # the clamp can put a skill exactly on the cube's face, where atanh is infinite
        u = np.arctanh(np.clip(np.asarray(skills, dtype=np.float64), -edge, edge))[:, None, :]
        ids = np.asarray(self._population.ids(), dtype=np.int64)
        mus = self._population.generator_means()[None]
        sigmas = self._population.stds()[None]
        log_density = (-0.5 * ((u - mus) / sigmas) ** 2 - np.log(sigmas)).sum(-1)
        weights = np.maximum(self._population.weights(), np.finfo(np.float64).tiny)
        return ids[np.argmax(log_density + np.log(weights)[None], axis=1)]

    def record_new_cells(self, skills: np.ndarray, new_cells: np.ndarray) -> None:
        """The training cells each of this epoch's trajectories added (in collection order), credited to the
        member that most likely drew its skill; only epochs whose skills came from the population count."""
        if not self._last_from_population or not self._member_regret:
            return
        keep = len(skills) - self.uniform_rows  # the uniform rows were drawn by no member
        skills, new_cells = np.asarray(skills)[:keep], np.asarray(new_cells, dtype=np.float64)[:keep]
        for member_id, cells in zip(self.member_of(skills), new_cells, strict=True):
            record = self._member_cells.setdefault(int(member_id), [0.0, 0.0])
            record[0] += 1.0
            record[1] += float(cells)

    def _regret_coverage_correlation(self) -> float:
        """Spearman's ρ over the members of the stage that just ended between the regret measured at its start
        and the new cells per trajectory their skills added during it (NaN with fewer than 3 such members)."""
        members = [i for i in self._member_regret if self._member_cells.get(i, [0.0])[0] > 0]
        regrets = [self._member_regret[i] for i in members]
        cells = [self._member_cells[i][1] / self._member_cells[i][0] for i in members]
        return rank_correlation(np.asarray(regrets), np.asarray(cells))

    def _confidence_points(self) -> tuple[Tensor, Tensor]:
        """atanh and Jacobian of the previous stage's final states (fixed during the 100 steps)."""
        if self._stage_states:
            points = np.concatenate(self._stage_states, axis=0)
        else:
            points = np.zeros((0, self.skill_dim))
        x = torch.as_tensor(points, dtype=torch.float32, device=self.device)
        return tanh_inverse_and_log_jacobian(x)

    def _generator_step(
        self,
        regret: RegretFn,
        means: Tensor,
        stds: Tensor,
        conf_u: Tensor,
        conf_log_jacobian: Tensor,
        keep_stats: bool,
    ) -> _StepStats | None:
        """One Adam step on loss = mean(−log q·R̂ − w2·kl) − w3·mean(conf) (docs/reference.md §7.3 step 4)."""
        s = self.settings
        mu, sigma = self._mu, self._sigma()
        z = torch.tanh(mu + sigma * self._noise(s.batch))  # reparameterised: gradient into μ, σ
        z_data = z.detach()
        log_q = tanh_normal_log_prob_of_data(z_data, mu, sigma)  # q at stopgrad(z), gradient into θ only
        r, value = self._call_regret(regret, z_data)
        r_hat = (r - r.mean()) / (r.std() + REGRET_STD_EPS)

        if s.kl_mode == "authors":
            kl = kl_surrogate(z, log_q, means, stds)
            kl_mean = kl.mean()
            policy_loss = (-s.gen_regret_weight * log_q * r_hat - s.gen_kl_weight * kl).mean()
        else:
            window_samples = self._window_samples(means, stds)
            log_p_window = mixture_log_prob(window_samples, means, stds)
            kl_mean = (log_p_window - tanh_normal_log_prob_of_data(window_samples, mu, sigma)).mean()
            policy_loss = (-s.gen_regret_weight * log_q * r_hat).mean() - s.gen_kl_weight * kl_mean

        log_q_points = normal_log_prob(conf_u, mu, sigma) - conf_log_jacobian
        conf = confidence_terms(log_q_points, s.batch, s.confidence_mode)
        conf_mean = conf.mean() if conf.numel() else None
        loss = policy_loss if conf_mean is None else policy_loss - s.gen_conf_weight * conf_mean

        self._optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if s.gen_grad_clip > 0:
            torch.nn.utils.clip_grad_norm_([self._mu, self._rho], s.gen_grad_clip)
        self._optimizer.step()

        if not keep_stats:
            return None
        entropy = (0.5 + HALF_LOG_2PI + torch.log(sigma.detach())).sum()
        return _StepStats(
            loss=float(loss.detach()),
            log_q=float(log_q.detach().mean()),
            entropy=float(entropy),
            kl=float(kl_mean.detach()),
            confidence=math.nan if conf_mean is None else float(conf_mean.detach()),
            value=math.nan if value is None else float(value.mean()),
            regret=float(r.mean()),
            regret_std=float(r.std()) if r.numel() > 1 else math.nan,
        )

    def _window_samples(self, means: Tensor, stds: Tensor) -> Tensor:
        """B samples of the uniform window mixture, clamped into q's open support (docs/reference.md §15.5)."""
        k = means.shape[0]
        rows = torch.as_tensor(self._rng.integers(0, k, self.settings.batch), device=self.device)
        samples = means[rows] + stds[rows] * self._noise(self.settings.batch)
        return samples.clamp(-MC_KL_CLAMP, MC_KL_CLAMP)

    # ---- state ----------------------------------------------------------------------------

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: plain Python values and CPU tensors only
        (loadable with ``torch.load(weights_only=True)``)."""
        optimizer_state = copy.deepcopy(self._optimizer.state_dict())
        for param_state in optimizer_state["state"].values():
            for key, value in param_state.items():
                if isinstance(value, Tensor):
                    param_state[key] = value.detach().cpu()
        stage_states = (
            np.concatenate(self._stage_states, axis=0) if self._stage_states else np.zeros((0, self.skill_dim))
        )
        return {
            "format": STATE_FORMAT,
            "version": STATE_VERSION,
            "skill_dim": self.skill_dim,
            "population": self._population.to_dict(),
            "mu": self._mu.detach().cpu().clone(),
            "rho": self._rho.detach().cpu().clone(),
            "optimizer": optimizer_state,
            "stage_epoch": self._stage_epoch,
            "num_boundaries": self._num_boundaries,
            "new_trial": torch.from_numpy(self._new_trial.points()),
            "last_trial": torch.from_numpy(self._last_trial.points()),
            "stage_states": torch.from_numpy(stage_states),
            "rng": self._rng.bit_generator.state,
            "diagnostic": {
                "torch_rng": self._diag_torch.get_state(),
                "member_regret": {str(k): v for k, v in self._member_regret.items()},
                "member_cells": {str(k): list(v) for k, v in self._member_cells.items()},
                "last_from_population": self._last_from_population,
            },
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`; ValueError (naming the key) if it doesn't fit this config."""
        try:
            self._load_state(state)
        except (KeyError, TypeError) as err:
            raise ValueError(f"bad SkillGenerator state: {err!r}") from err

    def _load_state(self, state: dict[str, Any]) -> None:
        version = state.get("version")
        if state.get("format") != STATE_FORMAT or version not in range(OLDEST_STATE_VERSION, STATE_VERSION + 1):
            raise ValueError(
                f"not a {STATE_FORMAT} v{OLDEST_STATE_VERSION}–v{STATE_VERSION} state (format={state.get('format')!r}, "
                f"version={version!r})"
            )
        d = self.skill_dim
        if state["skill_dim"] != d:
            raise ValueError(f"state skill_dim {state['skill_dim']} != {d}")
        snapshot = state["population"] if version >= 2 else _with_generator_means(state["population"], state["generators"])
        population = Population.from_dict(snapshot)
        s = self.settings
        expected = (d, s.population_size, s.dedup_threshold, s.min_weight_factor)
        found = (population.dim, population.max_size, population.dedup_threshold, population.min_weight_factor)
        if found != expected:
            raise ValueError(f"state population (dim, max_size, dedup, min_weight) {found} != config {expected}")
        mu, rho = torch.as_tensor(state["mu"]), torch.as_tensor(state["rho"])
        if mu.shape != (d,) or rho.shape != (d,):
            raise ValueError(f"state 'mu'/'rho' must have shape ({d},)")
        trials = {}
        for key in ("new_trial", "last_trial", "stage_states"):
            trials[key] = _as_points(state[key], d, f"state[{key!r}]")
        stage_epoch, num_boundaries = int(state["stage_epoch"]), int(state["num_boundaries"])
        if stage_epoch < 0 or num_boundaries < 0:
            raise ValueError("state 'stage_epoch'/'num_boundaries' must be >= 0")
        rng = np.random.default_rng()
        try:
            rng.bit_generator.state = state["rng"]
        except (ValueError, TypeError, KeyError) as err:
            raise ValueError(f"bad state 'rng': {err}") from err
        # Checkpoints written before the regret/coverage diagnostic have no "diagnostic": it starts afresh.
        diag = state.get("diagnostic")
        diag_torch = torch.Generator(device="cpu")
        diag_torch.set_state(self._diag_torch.get_state())
        member_regret: dict[int, float] = {}
        member_cells: dict[int, list[float]] = {}
        last_from_population = False
        if diag is not None:
            try:
                diag_torch.set_state(torch.as_tensor(diag["torch_rng"], dtype=torch.uint8).cpu())
                member_regret = {int(k): float(v) for k, v in diag["member_regret"].items()}
                member_cells = {int(k): [float(a), float(b)] for k, (a, b) in diag["member_cells"].items()}
                last_from_population = bool(diag["last_from_population"])
            except (RuntimeError, ValueError, TypeError, KeyError, AttributeError) as err:
                raise ValueError(f"bad state 'diagnostic': {err!r}") from err

        new_mu = mu.detach().to(device=self.device, dtype=torch.float32).clone().requires_grad_(True)
        new_rho = rho.detach().to(device=self.device, dtype=torch.float32).clone().requires_grad_(True)
        optimizer = torch.optim.Adam([new_mu, new_rho], lr=self.settings.gen_lr)
        optimizer.load_state_dict(state["optimizer"])

        # Everything validated: commit.
        self._mu, self._rho, self._optimizer = new_mu, new_rho, optimizer
        self._population = population
        self._new_trial = SeenBuffer(d)
        self._new_trial.extend(trials["new_trial"])
        self._last_trial = SeenBuffer(d)
        self._last_trial.extend(trials["last_trial"])
        self._stage_states = [trials["stage_states"]] if len(trials["stage_states"]) else []
        self._stage_epoch = stage_epoch
        self._num_boundaries = num_boundaries
        self._rng = rng
        self._diag_torch = diag_torch
        self._member_regret, self._member_cells = member_regret, member_cells
        self._last_from_population = last_from_population
