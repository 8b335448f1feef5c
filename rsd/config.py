"""Training configuration: one flat dataclass, three presets, validation and ``key=value`` overrides.

Every field carries its documentation in ``dataclasses.field(metadata={"doc": ...})`` (collected in
:data:`FIELD_DOCS`), so ``rsd train --help`` and ``rsd config show`` print the same text as this file.
Section references (``docs/reference.md §n``) point at ``docs/reference.md``, the description of what the
authors' code does and where it differs from the paper.

Typical use::

    cfg = make_config("cpu", "rsd", "pointmaze-large", seed=1)
    cfg = apply_overrides(cfg, ["batch_size=512", "kl_mode=mc"])
    cfg = resolve(cfg)          # fill the "auto" values (skill_dim, grad_clip_norm, dual_lambda_init)
    validate(cfg)               # ConfigError with a readable message on any bad value

A bare ``TrainConfig()`` carries the authors' sizes (hidden 1024, batch 1024, buffer 3e6) even though its
``preset`` label says ``cpu``; always build configurations with :func:`make_config`, which applies the preset.
The three run-length fields (``total_env_steps``, ``checkpoint_every``, ``eval_every``) default to the
``cpu`` preset's values, matching the default label.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import hashlib
import json
import math
import os
import typing
from dataclasses import dataclass
from typing import Any

from rsd._gym_ids import BUILTIN_ENVS

METHODS: tuple[str, ...] = ("rsd", "metra", "lsd", "diayn", "dads")
#: The methods a user's module added with rsd.methods.register, name → class (the one table; kept here so that
#: validation reads it without importing the methods).
REGISTERED_METHODS: dict[str, Any] = {}
PRESETS: tuple[str, ...] = ("authors", "paper", "cpu")
PRECISIONS: tuple[str, ...] = ("fp32", "bf16")
#: CoverCoords protocols (docs/reference.md §8.1, §15.13) and zero-shot success rules (§15.10), as the evaluation
#: settings name them; rsd.storage.results, the results' schema, reads them from here.
COVER_PROTOCOLS: tuple[str, ...] = ("authors", "metra")
SUCCESS_RULES: tuple[str, ...] = ("early-stop", "final-distance")
#: The regret-aware generator's switches (docs/config.md, "generator").
KL_MODES: tuple[str, ...] = ("authors", "mc")
CONFIDENCE_MODES: tuple[str, ...] = ("chunked", "global")
#: ``repr_direction``: the unit vector RSD's φ objective rewards a step of ψ along (rsd.methods.rsd.rsd_phi_terms).
REPR_DIRECTIONS: tuple[str, ...] = ("goal", "skill")
STAGE_RULES: tuple[str, ...] = ("authors", "fixed")
EXPLORE_TYPES: tuple[str, ...] = ("generator", "uniform")
BASELINE_SETTINGS: tuple[str, ...] = ("shared", "own")
SKILL_TYPES: tuple[str, ...] = ("continuous", "discrete")
OBS_TYPES: tuple[str, ...] = ("state", "pixels")
#: The kitchen's controls (``rsd.envs.kitchen.CONTROLS``, which a test compares with this).
KITCHEN_CONTROLS: tuple[str, ...] = ("end_effector", "joint_velocity")
#: The envs with pixel observations (``rsd.envs.PIXEL_ENVS``, which a test compares with this).
PIXEL_ENVS: tuple[str, ...] = ("kitchen",)
#: Features METRA's CNN encoder gives a 64×64 pixel observation (``rsd.nets.PixelEncoder``; a test checks it).
PIXEL_FEATURES = 1536
#: The built-in envs: the table rsd.envs registers (rsd._gym_ids), read without importing MuJoCo or the envs.
ENV_NAMES: tuple[str, ...] = tuple(BUILTIN_ENVS)


#: Seeds seed numpy, torch and the core's generators; all take 32 bits.
SEED_LIMIT = 2**32
#: The largest total_env_steps accepted: far beyond any run (the paper's longest is ~3·10^8), small enough
#: that progress counts stay exact.
MAX_ENV_STEPS = 10**12
#: The largest value any other integer field accepts (exact in a float, as JSON readers need).
MAX_INT = 2**53
#: The most seeds one process trains together (`rsd train --seeds`, `rsd sweep --vectorize`); each has its
#: own replay buffer and envs in memory.
MAX_SEEDS_PER_PROCESS = 64

#: ``compile_mode`` values: eager (empty), or a ``torch.compile`` mode.
COMPILE_MODES: tuple[str, ...] = ("", "default", "reduce-overhead", "max-autotune")

#: Fields that may change between a run and its resumption; every other field enters :func:`config_hash`.
RESUME_MUTABLE_FIELDS: frozenset[str] = frozenset(
    {"total_env_steps", "out", "device", "tensorboard", "checkpoint_every", "eval_every", "torch_threads",
     "eval_protocols", "eval_zero_shot", "eval_success_rule", "eval_pictures", "compile_mode"}
)

#: One epoch of the cpu preset on pointmaze at 2×256 / batch 256 costs about 2.5 s on the 2-core
#: machine (measured 2.6 s at G=150, docs/config.md), so 240 epochs × 4 800 steps ≈ 10 minutes.
CPU_TOTAL_ENV_STEPS = 240 * 16 * 300
#: docs/reference.md §3: 20 000 epochs × 16 paths × 300 steps.
AUTHORS_TOTAL_ENV_STEPS = 20_000 * 16 * 300


class ConfigError(ValueError):
    """A configuration value, preset, override or flag is invalid; the message says which and why."""


def _f(default: Any, doc: str, group: str) -> Any:
    return dataclasses.field(default=default, metadata={"doc": doc, "group": group})


@dataclass
class TrainConfig:
    """Every setting of a training run (names are the contract read by the trainer, methods and generator)."""

    # --- run ---
    env: str = _f("pointmaze-large", "environment name (rsd.envs.ENV_NAMES; docs/reference.md §1, §12), a name "
                  "given to rsd.envs.register, or a module:callable spec (docs/envs.md)", "run")
    env_import: str = _f("", "comma-separated modules imported before the env and the method are looked up: the "
                         "modules that register a user env or method (rsd train --import; docs/envs.md, "
                         "docs/library.md)", "run")
    method: str = _f("rsd", "algorithm: rsd | metra | lsd | diayn | dads (docs/reference.md §3-§7, §9)", "run")
    preset: str = _f("cpu", "preset the other defaults came from: authors | paper | cpu (docs/reference.md §10, §14)", "run")
    seed: int = _f(0, "random seed for torch, numpy, the envs and the replay buffer", "run")
    device: str = _f("cpu", "torch device: cpu | cuda | cuda:N", "run")
    precision: str = _f(
        "fp32", "fp32 | bf16 (autocast around forward passes; φ's output layer and losses stay fp32)", "run"
    )
    bf16_representation: bool = _f(
        False,
        "with precision bf16, run every representation net (φ; DIAYN's q, DADS's skill dynamics) in bf16. RSD's and "
        "METRA's φ run bf16 anyway with bf16_paired_phi; with that off this is the plain bf16 forward, which blurs "
        "φ(s')−φ(s) at the 1/T step size RSD's constraint works at (cpu preset, seed 0, evaluations at epochs "
        "40-80: CoverCoords 22-32 vs 40-44 in fp32); policy and Q run bf16 either way",
        "run",
    )
    bf16_paired_phi: bool = _f(
        True,
        "with precision bf16, run RSD's and METRA's φ in bf16 too, with φ(s') carried as φ(s) plus a difference "
        "propagated layer by layer (rsd.nets.MLP.paired_forward) so φ(s')−φ(s) keeps bf16's relative precision of "
        "the step instead of |φ|'s (median error of Δφ against fp64 at |φ|≈40-80: 1.4-3.4 % paired vs 95-103 % plain "
        "bf16). Same matrix products as a plain bf16 forward. false = φ in fp32 (or plain bf16 with "
        "bf16_representation). Runs written before this field existed read it as false",
        "run",
    )
    out: str = _f("runs", "folder under which the run folder {env}__{method}__{seed}__{time} is created", "run")
    total_env_steps: int = _f(
        CPU_TOTAL_ENV_STEPS, "length of the run in environment steps (--steps; docs/reference.md §3: authors 9.6e7)", "run"
    )
    tensorboard: bool = _f(False, "also write TensorBoard event files (needs the tensorboard package)", "run")
    checkpoint_every: int = _f(20, "epochs between checkpoints (the last 3 are kept)", "run")
    eval_every: int = _f(50, "epochs between evaluations (CoverCoords etc., docs/reference.md §8.1: 500); 0 = off", "run")
    eval_protocols: str = _f(
        "authors", "CoverCoords protocols of the periodic evaluation, comma-separated: authors (100 U[-1,1]^d "
        "skills, stochastic) | metra (48 prior skills, deterministic) (docs/reference.md §8.1, §15.13)", "run"
    )
    eval_zero_shot: bool = _f(False, "the periodic evaluation also runs zero-shot goal reaching (mazes; docs/reference.md §8.2)", "run")
    eval_success_rule: str = _f(
        "early-stop", "zero-shot success rule: early-stop (authors' iod code) | final-distance (docs/reference.md §15.10)", "run"
    )
    eval_pictures: bool = _f(False, "the periodic evaluation also draws its pictures into pictures/", "run")
    torch_threads: int = _f(0, "torch.set_num_threads value; 0 = torch's default", "run")
    compile_mode: str = _f(
        "", "torch.compile the networks for the gradient steps: empty = eager; default | reduce-overhead (CUDA "
        "graphs on a GPU) | max-autotune. Single runs only (not --seeds groups); the same arithmetic up to rounding "
        "(docs/precision.md, \"A compiled step\")", "run"
    )

    # --- rollouts ---
    max_path_length: int = _f(300, "T: steps per trajectory, every path exactly T long (docs/reference.md §3)", "rollouts")
    trajectories_per_epoch: int = _f(16, "B: trajectories collected per epoch, one skill each (docs/reference.md §3)", "rollouts")
    obs_type: str = _f(
        "state", "state | pixels (kitchen only: METRA's 64×64 RGB frames, frame_stack of them stacked, each network "
        "behind its own copy of METRA's CNN encoder; docs/envs.md, docs/reference.md §9.4)", "rollouts"
    )
    kitchen_control: str = _f(
        "", "end_effector | joint_velocity (kitchen only; empty = end_effector there, METRA's mocap control of the "
        "hand; joint_velocity is Gymnasium-Robotics' 9 joint velocities; docs/envs.md)", "rollouts"
    )
    frame_stack: int = _f(3, "frames stacked in a pixel observation (METRA's kitchen: 3); unused with obs_type=state", "rollouts")

    # --- updates ---
    grad_steps_per_epoch: int = _f(150, "gradient iterations per epoch (docs/reference.md §3, trans_optimization_epochs)", "updates")
    batch_size: int = _f(1024, "minibatch transitions, uniform with replacement (docs/reference.md §3)", "updates")
    buffer_size: int = _f(3_000_000, "replay capacity in transitions, FIFO (docs/reference.md §3, §15.1: r2/paper 3e6)", "updates")
    min_buffer_size: int = _f(10_000, "transitions stored before updates and the generator start (docs/reference.md §3)", "updates")
    hidden_dim: int = _f(1024, "width of every hidden layer of π, Q, φ (docs/reference.md §2)", "updates")
    hidden_layers: int = _f(2, "hidden layers of every MLP (docs/reference.md §2)", "updates")
    skill_type: str = _f(
        "continuous", "continuous (z in R^d) | discrete (one-hot z of dimension skill_dim; METRA's --discrete 1: "
        "METRA/LSD/RSD use zero-centred one-hot in the inner product, DIAYN a categorical discriminator, RSD a "
        "softmax generator; DADS is continuous only; docs/reference.md §9.4)", "updates"
    )
    skill_dim: int | None = _f(None, "d: skill dimension; auto: 2 for pointmaze-*, 4 for the ant envs, 24 for kitchen, a user env's registered skill_dim (docs/reference.md §10, §15.2)", "updates")
    lr_policy: float = _f(1e-4, "Adam lr of the policy π (docs/reference.md §2)", "updates")
    lr_q: float = _f(1e-4, "Adam lr of the twin Q (docs/reference.md §2)", "updates")
    lr_alpha: float = _f(
        1e-4, "Adam lr of log α (docs/reference.md §2, §6.2); 0 = α stays at alpha_init (METRA's kitchen recipe, "
        "its --sac_lr_a -1)", "updates"
    )
    lr_phi: float | None = _f(
        None, "Adam lr of the encoder φ (DADS: of its skill dynamics); auto: 1e-3 (RSD's code, docs/reference.md "
        "§2, §15.1), for the baselines 1e-3 with baseline_settings=shared and 1e-4 (METRA's code) with own", "updates"
    )
    lr_dual: float = _f(1e-4, "Adam lr of log λ (docs/reference.md §5.1)", "updates")
    gamma: float = _f(0.99, "discount γ (docs/reference.md §6.2)", "updates")
    tau: float = _f(0.005, "Polyak rate of the target Qs (docs/reference.md §6.2)", "updates")
    alpha_init: float = _f(0.01, "initial SAC temperature α₀ (docs/reference.md §2, §6.2)", "updates")
    target_entropy_coef: float = _f(1.0, "target entropy H̄ = −A/2 · coef (docs/reference.md §6.2)", "updates")
    grad_clip_norm: float | None = _f(
        None, "global grad-norm clip of every update; 0 = off; auto: 3 for rsd, off for the baselines (docs/reference.md §2)", "updates"
    )
    dual_lambda_init: float | None = _f(
        None, "initial dual λ₀; auto: 20 for rsd, 30 for metra, 20 otherwise/unused (docs/reference.md §2, §9.1)", "updates"
    )
    dual_slack: float = _f(1e-3, "ε of the dual constraint (applied as ε/T for rsd; docs/reference.md §5, §9.1)", "updates")

    # --- rsd representation / reward ---
    repr_max_step: int = _f(300, "k: reward clip ±k/T before the ×T scaling (docs/reference.md §6.1)", "rsd")
    repr_step_scale: float = _f(
        1.0, "c: the constraint bounds one step of ψ by c/T and the reward's unit δ is c/T (docs/reference.md §5, "
        "§6.1: c = 1)", "rsd"
    )
    centring_weight: float = _f(1.0, "weight of the start-state centring term −‖ψ(s₀)‖ (docs/reference.md §5, §15.14)", "rsd")
    repr_direction: str = _f(
        "goal", "the direction φ's objective rewards ψ's step along: goal = toward the skill from ψ(s), (z − ψ(s))/‖·‖ "
        "(the paper's and the authors') | skill = the skill's own direction z/‖z‖, METRA's, wherever ψ(s) is (a "
        "diagnostic of ψ's early narrowing; the reward stays RSD's; docs/results.md)", "rsd"
    )

    # --- rsd skill generator ---
    gen_lr: float = _f(3e-2, "Adam lr of the skill generator, re-created every stage (docs/reference.md §7.1, §7.3)", "generator")
    gen_steps: int = _f(100, "generator gradient steps per stage (docs/reference.md §7.3)", "generator")
    gen_init_std: float = _f(0.3, "generator std at every reset σ₀ (docs/reference.md §7.1)", "generator")
    gen_std_min: float = _f(0.1, "lower clamp of the generator std (docs/reference.md §7.1)", "generator")
    gen_std_max: float = _f(0.5, "upper clamp of the generator std (docs/reference.md §7.1)", "generator")
    gen_grad_clip: float = _f(3.0, "grad-norm clip of the generator step; 0 = off (docs/reference.md §7.3)", "generator")
    gen_value_samples: int = _f(3, "action samples in V(z) of the regret estimate (docs/reference.md §7.6)", "generator")
    gen_kl_weight: float = _f(10.0, "w2 = α₁: weight of the KL/diversity term (docs/reference.md §7.3, §10: paper 5)", "generator")
    gen_conf_weight: float = _f(3.0, "w3 = α₂: weight of the seen-state confidence (docs/reference.md §7.3, §10: paper 1)", "generator")
    population_size: int = _f(20, "l: maximum size of the population P_z (docs/reference.md §7.2, §10: paper 15)", "generator")
    stage_repeat: int = _f(3, "stage length = stage_repeat · |P_z| epochs (docs/reference.md §7.3)", "generator")
    dedup_threshold: float = _f(0.1, "a new generator whose mean is this close to a member is dropped (docs/reference.md §7.3)", "generator")
    min_weight_factor: float = _f(0.1, "mixture weight floor = factor / population_size (docs/reference.md §7.4)", "generator")
    kl_mode: str = _f("authors", "authors (single-sample surrogate) | mc (Monte-Carlo KL) (docs/reference.md §15.5)", "generator")
    confidence_mode: str = _f("chunked", "chunked (authors' 16-chunk max) | global (paper's max) (docs/reference.md §15.6)", "generator")
    stage_rule: str = _f("authors", "authors (3·|P_z| epochs) | fixed (fixed_stage_epochs) (docs/reference.md §15.3)", "generator")
    fixed_stage_epochs: int = _f(50, "stage length in epochs when stage_rule=fixed (docs/reference.md §15.3)", "generator")
    explore_type: str = _f("generator", "skills after buffer-ready: generator | uniform U[-1,1]^d (docs/reference.md §7.4)", "generator")
    explore_uniform_fraction: float = _f(
        0.0, "with explore_type=generator, the share of each epoch's B skills drawn from U[-1,1]^d instead of P_z "
        "(rounded to whole skills; 0 = the authors' all-P_z; docs/results.md)", "generator"
    )
    gen_regret_weight: float = _f(
        1.0, "weight of the standardised regret in the generator's loss; 0 = a generator trained on diversity and "
        "confidence only (an ablation; the authors' and paper's 1; docs/results.md)", "generator"
    )

    # --- baselines ---
    baseline_settings: str = _f(
        "shared", "shared: METRA, LSD, DIAYN and DADS learn with RSD's settings; own: with METRA's code's values "
        "where they differ (φ lr 1e-4; docs/reference.md §9.3)", "baselines"
    )
    dads_alt_skills: int = _f(100, "L: alternative skills in the DADS reward (docs/reference.md §9.2)", "baselines")
    lsd_spectral_norm: bool = _f(True, "spectral norm on every linear layer of LSD's φ (docs/reference.md §9.2)", "baselines")


FIELDS: tuple[dataclasses.Field[Any], ...] = dataclasses.fields(TrainConfig)
FIELD_NAMES: tuple[str, ...] = tuple(f.name for f in FIELDS)
FIELD_DOCS: dict[str, str] = {f.name: f.metadata["doc"] for f in FIELDS}
FIELD_GROUPS: dict[str, str] = {f.name: f.metadata["group"] for f in FIELDS}
_HINTS = {name: t for name, t in typing.get_type_hints(TrainConfig).items() if name in FIELD_DOCS}
#: The fields whose value may be None: "auto", a value :func:`resolve` fills in from the method and env.
AUTO_FIELDS: frozenset[str] = frozenset(n for n, t in _HINTS.items() if type(None) in typing.get_args(t))
#: Each field's type (for an auto field, the type of its resolved value).
FIELD_TYPES: dict[str, type] = {
    name: next(a for a in typing.get_args(t) if a is not type(None)) if name in AUTO_FIELDS else t
    for name, t in _HINTS.items()
}
GROUP_TITLES: dict[str, str] = {
    "run": "run",
    "rollouts": "rollouts",
    "updates": "updates (SAC, φ, dual)",
    "rsd": "RSD representation and reward",
    "generator": "RSD skill generator",
    "baselines": "baselines",
}


@functools.cache
def _section_type(group: str, extra: tuple[tuple[str, type], ...]) -> type:
    fields = [(name, _HINTS[name]) for name in FIELD_NAMES if FIELD_GROUPS[name] == group]
    return dataclasses.make_dataclass(f"{group.title()}Settings", [*fields, *extra], frozen=True)


def section(cfg: Any, group: str, **extra: Any) -> Any:
    """The fields of one group of :data:`GROUP_TITLES` in ``cfg`` (plus ``extra`` values), as a frozen record:
    what one owner reads (the generator reads its ``generator`` group), with each field declared once, here in
    :class:`TrainConfig`."""
    if group not in GROUP_TITLES:
        raise KeyError(f"unknown config group {group!r}; groups: {', '.join(GROUP_TITLES)}")
    kind = _section_type(group, tuple((k, type(v)) for k, v in extra.items()))
    names = [f.name for f in dataclasses.fields(kind) if f.name not in extra]
    return kind(**{name: getattr(cfg, name) for name in names}, **extra)

_CHOICES: dict[str, tuple[str, ...]] = {
    "preset": PRESETS,
    "precision": PRECISIONS,
    "kl_mode": KL_MODES,
    "confidence_mode": CONFIDENCE_MODES,
    "repr_direction": REPR_DIRECTIONS,
    "stage_rule": STAGE_RULES,
    "explore_type": EXPLORE_TYPES,
    "eval_success_rule": SUCCESS_RULES,
    "baseline_settings": BASELINE_SETTINGS,
    "skill_type": SKILL_TYPES,
    "obs_type": OBS_TYPES,
    "compile_mode": COMPILE_MODES,
}

_AUTHORS_RUN = {"total_env_steps": AUTHORS_TOTAL_ENV_STEPS, "checkpoint_every": 100, "eval_every": 500}

#: Per preset, the values that differ from the TrainConfig defaults (which are the authors' values, docs/reference.md §14).
PRESET_VALUES: dict[str, dict[str, Any]] = {
    "authors": dict(_AUTHORS_RUN),
    # Paper table (docs/reference.md §10) where it differs from the script: α₁ 5, α₂ 1, l 15. The paper's d = 2 for the
    # point maze is what skill_dim=auto already gives.
    "paper": {**_AUTHORS_RUN, "gen_kl_weight": 5.0, "gen_conf_weight": 1.0, "population_size": 15},
    # Sized for the 2-core CPU (docs/config.md): 2×256 and batch 256 cut an epoch from 47 s to
    # 2.6 s on pointmaze; a 1e6 buffer holds the whole ~1.15M-step run at a third of the memory.
    "cpu": {
        "hidden_dim": 256,
        "batch_size": 256,
        "buffer_size": 1_000_000,
        "total_env_steps": CPU_TOTAL_ENV_STEPS,
        "checkpoint_every": 20,
        "eval_every": 50,
        # The paper's generator weights (as in `paper`) rather than the authors' antmaze script's: on pointmaze at
        # 120 epochs they lifted RSD from 42 / 18 / 35 to 53 / 31 / … cells on seeds 0 / 1 / 2 (docs/results.md).
        "gen_kl_weight": 5.0,
        "gen_conf_weight": 1.0,
        "population_size": 15,
    },
}


def _unknown(kind: str, value: object, valid: tuple[str, ...]) -> ConfigError:
    return ConfigError(f"unknown {kind} {value!r}; valid {kind}s are: {', '.join(valid)}")


#: Per env, the values that every preset takes there (after the preset's own). The kitchen runs METRA's kitchen
#: recipe (its README: T 50, 8 paths per epoch, 100 gradient steps, minibatch 256, buffer 1e5, discrete skills
#: of dimension 24, α fixed at its initial 0.01 by --sac_lr_a -1); evaluations every 125 epochs = 50,000 steps,
#: so the appendix's 100k / 200k / 300k / 400k steps are evaluated (docs/reference.md §9.4).
ENV_VALUES: dict[str, dict[str, Any]] = {
    "kitchen": {
        "kitchen_control": "end_effector",
        "max_path_length": 50,
        "trajectories_per_epoch": 8,
        "grad_steps_per_epoch": 100,
        "batch_size": 256,
        "buffer_size": 100_000,
        "skill_type": "discrete",
        "lr_alpha": 0.0,
        "total_env_steps": 400_000,
        "eval_every": 125,
        "checkpoint_every": 50,
    },
}


#: Per (preset, env), values on top of :data:`ENV_VALUES`: the authors' and the paper's kitchen runs see pixels
#: (METRA's kitchen recipe, which the RSD authors' code follows: its kitchen asserts a pixel encoder); the cpu
#: preset keeps the kitchen's state observations, as a 2-core CPU cannot train the CNNs (docs/envs.md).
PRESET_ENV_VALUES: dict[tuple[str, str], dict[str, Any]] = {
    ("authors", "kitchen"): {"obs_type": "pixels"},
    ("paper", "kitchen"): {"obs_type": "pixels"},
}


def make_config(preset: str = "cpu", method: str = "rsd", env: str = "pointmaze-large", **overrides: Any) -> TrainConfig:
    """TrainConfig for ``preset`` with ``method``/``env`` set and keyword overrides applied (not yet resolved).

    The preset's values come first, then the env's (:data:`ENV_VALUES`, :data:`PRESET_ENV_VALUES`), then
    ``overrides``."""
    if preset not in PRESETS:
        raise _unknown("preset", preset, PRESETS)
    user: dict[str, Any] = {}
    if env not in ENV_NAMES:  # a user env: its registration may name its episode length
        try:
            spec = _user_env(env, str(overrides.get("env_import", "")))
        except ConfigError:
            spec = None  # validate() names what is wrong, once every override is in
        if spec is not None and spec.max_path_length is not None:
            user["max_path_length"] = spec.max_path_length
    values: dict[str, Any] = {**PRESET_VALUES[preset], **ENV_VALUES.get(env, {}), **user,
                              **PRESET_ENV_VALUES.get((preset, env), {}), "preset": preset,
                              "method": method, "env": env}
    for key, value in overrides.items():
        if key == "preset":
            raise ConfigError("the preset is chosen by make_config's first argument, not an override")
        _check_key(key)
        values[key] = _check_type(key, value)
    return TrainConfig(**values)


#: The value of each field that means "auto" (resolved by :func:`auto_value`): None, and for the one string field
#: the empty string (unset).
AUTO_MARKERS: dict[str, Any] = {"kitchen_control": "", **dict.fromkeys(sorted(AUTO_FIELDS))}
#: How configs written before "auto" was None spelled it, numbers that could be mistaken for values (lr_phi 0
#: was auto while grad_clip_norm 0 is off): :func:`from_dict` reads them as auto, and :func:`config_hash` hashes
#: an unresolved auto as them, so stored configs keep their meaning and their hashes.
LEGACY_AUTO_MARKERS: dict[str, Any] = {"skill_dim": 0, "grad_clip_norm": -1.0, "dual_lambda_init": 0.0, "lr_phi": 0.0}
#: φ's learning rate in RSD's code (all methods there) and in METRA's code (its common_lr).
RSD_CODE_LR_PHI = 1e-3
METRA_CODE_LR_PHI = 1e-4


def auto_value(name: str, method: str, env: str, baseline_settings: str = "shared") -> Any:
    """The value an "auto" field takes for ``method`` on ``env`` — the one place these rules live.

    skill_dim: 2 on pointmaze, 4 on the ant envs, 24 on kitchen (docs/reference.md §14, §15.2). grad_clip_norm: 3 for RSD,
    off (0) for the baselines (docs/reference.md §2). dual_lambda_init: 30 for METRA (METRA's main), 20
    otherwise (RSD's main; LSD, DIAYN and DADS have no dual variable). lr_phi: 1e-3, or 1e-4 for a baseline
    with ``baseline_settings`` = own (docs/reference.md §9.3).
    """
    if name == "kitchen_control":
        return "end_effector" if env == "kitchen" else ""  # METRA's control; no other env has one
    if name == "skill_dim":
        if env.startswith("pointmaze"):
            return 2
        if env.startswith("ant"):
            return 4
        if env == "kitchen":
            return 24  # METRA's kitchen recipe and the paper's appendix (discrete skills)
        spec = _user_env(env) if env not in ENV_NAMES else None
        if spec is not None and spec.skill_dim is not None:
            return spec.skill_dim
        raise ConfigError(f"skill_dim = 0 (auto) is only defined for the built-in envs and for envs registered with "
                          f"skill_dim=; give --set skill_dim=N for {env!r}")
    if name == "grad_clip_norm":
        return 3.0 if method == "rsd" else 0.0
    if name == "dual_lambda_init":
        return 30.0 if method == "metra" else 20.0
    if name == "lr_phi":
        return METRA_CODE_LR_PHI if method != "rsd" and baseline_settings == "own" else RSD_CODE_LR_PHI
    raise KeyError(f"{name!r} has no auto value")


def resolve(cfg: TrainConfig) -> TrainConfig:
    """A copy with the auto values filled in: skill_dim, grad_clip_norm, dual_lambda_init, lr_phi (idempotent)."""
    changes = {}
    if cfg.env not in ENV_NAMES:  # a user env's auto values come from its registration: import it first
        try:
            _user_env(cfg.env, cfg.env_import)
        except ConfigError:
            pass  # left for validate() to name
    for name in AUTO_MARKERS:
        if is_auto(cfg, name):
            try:
                changes[name] = auto_value(name, cfg.method, cfg.env, cfg.baseline_settings)
            except ConfigError:
                pass  # an unknown env: left as is, for validate() to name the env
    return dataclasses.replace(cfg, **changes)


def is_auto(cfg: Any, name: str) -> bool:
    """Whether ``cfg.<name>`` is still "auto" (its :data:`AUTO_MARKERS` value)."""
    value = getattr(cfg, name)
    return value is None if AUTO_MARKERS[name] is None else value == AUTO_MARKERS[name]


def resolved(cfg: Any, name: str) -> Any:
    """``cfg.<name>``, which must not be "auto": networks are built from resolved configs only."""
    if is_auto(cfg, name):
        raise ValueError(f"{name} is still auto; build networks from rsd.config.resolve(cfg)")
    return getattr(cfg, name)


# ---------------------------------------------------------------- validation

_POSITIVE_INTS = (
    "total_env_steps",
    "checkpoint_every",
    "max_path_length",
    "trajectories_per_epoch",
    "grad_steps_per_epoch",
    "batch_size",
    "buffer_size",
    "min_buffer_size",
    "hidden_dim",
    "hidden_layers",
    "skill_dim",
    "repr_max_step",
    "gen_steps",
    "gen_value_samples",
    "population_size",
    "stage_repeat",
    "fixed_stage_epochs",
    "dads_alt_skills",
    "frame_stack",
)
_NON_NEGATIVE_INTS = ("seed", "eval_every", "torch_threads")
_POSITIVE_FLOATS = ("repr_step_scale", "lr_policy", "lr_q", "lr_phi", "lr_dual", "gen_lr", "alpha_init", "dual_lambda_init")
_NON_NEGATIVE_FLOATS = (
    "lr_alpha",
    "dual_slack",
    "centring_weight",
    "gen_grad_clip",
    "gen_kl_weight",
    "gen_conf_weight",
    "gen_regret_weight",
    "dedup_threshold",
    "grad_clip_norm",
)


def validate(cfg: TrainConfig, *, device_must_exist: bool = True) -> None:
    """Raise ConfigError naming the first problem found; auto values are checked after :func:`resolve`.

    ``device_must_exist=False`` checks only the device's spelling (a stored run opened on another machine), and
    does not try the renderer pixel observations need.
    """
    _validate_types(cfg)
    if cfg.method not in METHODS:
        _check_user_method(cfg)
    if cfg.env not in ENV_NAMES:
        _check_user_env(cfg)
    if cfg.preset not in PRESETS:
        raise _unknown("preset", cfg.preset, PRESETS)
    cfg = resolve(cfg)
    for name in sorted(AUTO_FIELDS):
        if getattr(cfg, name) is None:
            raise ConfigError(f"{name} is auto, which has no value for method {cfg.method!r} on env {cfg.env!r}; "
                              f"give --set {name}=VALUE")
    for name, choices in _CHOICES.items():
        value = getattr(cfg, name)
        if value not in choices:
            raise ConfigError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    for name in FIELD_NAMES:
        value = getattr(cfg, name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{name} must be a finite number; got {value!r}")
    for name in _POSITIVE_INTS + _POSITIVE_FLOATS:
        if getattr(cfg, name) <= 0:
            raise ConfigError(f"{name} must be > 0; got {getattr(cfg, name)!r}")
    for name in _NON_NEGATIVE_INTS + _NON_NEGATIVE_FLOATS:
        if getattr(cfg, name) < 0:
            raise ConfigError(f"{name} must be >= 0; got {getattr(cfg, name)!r}")
    _validate_observations(cfg)  # before the sizes: a setting that cannot run at all is named before its memory
    _validate_sizes(cfg)
    _validate_ranges(cfg)
    if device_must_exist:  # what this machine can run (a stored run may come from a larger one)
        if cfg.torch_threads > max_torch_threads():
            raise ConfigError(f"torch_threads must be <= {max_torch_threads()} ({THREADS_PER_CORE_LIMIT} × the "
                              f"{os.cpu_count()} cores here); got {cfg.torch_threads}")
        validate_device(cfg.device)
        if cfg.obs_type == "pixels":
            validate_renderer()
    else:
        _check_device_name(cfg.device)
    if not cfg.out.strip():
        raise ConfigError("out must be a non-empty folder path")


def _user_env(name: str, modules: str = "") -> Any:
    """The registration of a user env (``rsd.envs.registry.EnvSpec``) after importing ``modules``; ConfigError
    naming what is wrong. Imported lazily: the built-in envs are validated without gymnasium."""
    from rsd.envs.registry import EnvError, import_modules, lookup

    try:
        import_modules(modules)
        spec = lookup(name)
    except EnvError as err:
        raise ConfigError(str(err)) from None
    if spec is None:
        raise ConfigError(f"unknown env {name!r}; valid envs are: {', '.join(ENV_NAMES)}; or a name given to "
                          "rsd.envs.register (after --import of the module that registers it), or a "
                          "module:callable spec")
    return spec


def _check_user_method(cfg: TrainConfig) -> None:
    """A method that is not built in must be registered (rsd.methods.register) by one of ``env_import``'s modules;
    the zero-shot variants are defined for the built-in methods only."""
    from rsd.envs.registry import EnvError, import_modules

    try:
        import_modules(cfg.env_import)
    except EnvError as err:
        raise ConfigError(str(err)) from None
    if cfg.method not in REGISTERED_METHODS:
        raise ConfigError(f"unknown method {cfg.method!r}; valid methods are: {', '.join(METHODS)}, or a name given "
                          "to rsd.methods.register (after --import of the module that registers it)")
    if cfg.eval_zero_shot:
        raise ConfigError(f"eval_zero_shot: zero-shot goal reaching is defined for {', '.join(METHODS)}, not for "
                          f"the registered method {cfg.method!r}; leave eval_zero_shot off")


def _check_user_env(cfg: TrainConfig) -> None:
    """A user env must import, build with Box spaces and give a valid coverage at its first reset; its goals, when
    the run evaluates them, must be states of the observation's size with finite coordinates."""
    spec = _user_env(cfg.env, cfg.env_import)
    from rsd.envs.registry import EnvError, make_user_env

    if cfg.skill_dim is None:
        auto_value("skill_dim", cfg.method, cfg.env)  # a clear error when the registration gives none
    try:
        env = make_user_env(spec, 0, 1)
        obs_size = int(env.observation_space.shape[0])
        env.close()
        if cfg.eval_zero_shot and spec.goals is not None:
            states, _ = spec.goal_list(0)
            if states is not None and states.shape[1] != obs_size:
                raise EnvError(f"env {spec.name!r}: goals returned states of {states.shape[1]} values; its "
                               f"observations have {obs_size}")
    except EnvError as err:
        raise ConfigError(str(err)) from None


def physical_memory() -> int | None:
    """Bytes of RAM of this machine, None where the OS does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def _human_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def memory_estimate(cfg: TrainConfig) -> dict[str, int]:
    """Bytes the run's replay buffer and networks need at most: ``{"buffer_size": …, "hidden_dim": …}``.

    The buffer allocates buffer_size transitions of 2·obs observation values (one byte each for pixels, four for
    states: :func:`buffer_obs_dtype`) and action + skill + 3 float32 words (all of them, even when the run is
    shorter: a resume may extend it), plus one start observation per path; the networks (policy, twin Q and their targets, the representation, and a previous-stage copy for
    RSD: at most 7 MLPs) each hold hidden_layers·hidden_dim² weights, stored with their gradient and Adam's two
    moments (4 copies of float32).
    """
    from rsd.envs import action_size, observation_size

    control = auto_value("kitchen_control", cfg.method, cfg.env) if not cfg.kitchen_control else cfg.kitchen_control
    obs, action = observation_size(cfg.env, cfg.obs_type, cfg.frame_stack), action_size(cfg.env, control)
    width = max(cfg.hidden_dim, min(obs, PIXEL_FEATURES) if cfg.obs_type == "pixels" else obs, action, cfg.skill_dim)
    obs_bytes = 1 if buffer_obs_dtype(cfg) == "uint8" else 4
    paths = -(-cfg.buffer_size // cfg.max_path_length)  # the start observations, one per path in the buffer
    buffer = cfg.buffer_size * (2 * obs * obs_bytes + (action + cfg.skill_dim + 3) * 4) + paths * obs * obs_bytes
    networks = 7 * (cfg.hidden_layers * width * width + 2 * width * (obs + cfg.skill_dim)) * 4 * 4
    return {"buffer_size": buffer, "hidden_dim": networks}


def buffer_obs_dtype(cfg: TrainConfig) -> str:
    """How the replay buffer stores observations: ``uint8`` for pixels (their values are 0..255), else ``float32``."""
    return "uint8" if cfg.obs_type == "pixels" else "float32"


def _validate_sizes(cfg: TrainConfig) -> None:
    if cfg.seed >= SEED_LIMIT:
        raise ConfigError(f"seed must be < 2**32 = {SEED_LIMIT}; got {cfg.seed}")
    if cfg.total_env_steps > MAX_ENV_STEPS:
        raise ConfigError(f"total_env_steps must be <= {MAX_ENV_STEPS:.0e}; got {cfg.total_env_steps}")
    for name in FIELD_NAMES:
        value = getattr(cfg, name)
        if FIELD_TYPES[name] is int and value > MAX_INT:
            raise ConfigError(f"{name} must be <= 2**53; got {value}")
    for name, limit in SIZE_LIMITS.items():
        if getattr(cfg, name) > limit:
            raise ConfigError(f"{name} must be <= {limit}; got {getattr(cfg, name)}")
    memory = physical_memory()
    if memory is None:
        return
    for name, need in memory_estimate(cfg).items():
        if need > memory:
            what = "the replay buffer" if name == "buffer_size" else "the networks and their optimiser state"
            raise ConfigError(f"{name} = {getattr(cfg, name)}: {what} would need {_human_bytes(need)}, more than "
                              f"this machine's memory ({_human_bytes(memory)})")


def _validate_observations(cfg: TrainConfig) -> None:
    if cfg.env == "kitchen":
        if cfg.kitchen_control not in ("", *KITCHEN_CONTROLS):
            raise _unknown("kitchen_control", cfg.kitchen_control, KITCHEN_CONTROLS)
    elif cfg.kitchen_control:
        raise ConfigError(f"kitchen_control applies to the kitchen only, not to {cfg.env!r}; leave it unset")
    if cfg.obs_type != "pixels":
        return
    if cfg.env not in PIXEL_ENVS:
        raise ConfigError(f"obs_type=pixels is available on {', '.join(PIXEL_ENVS)} only, not on {cfg.env!r}; "
                          "use obs_type=state")
    if cfg.method in ("dads", "lsd"):
        raise ConfigError(f"obs_type=pixels is not implemented for {cfg.method} (DADS predicts the next "
                          "observation, LSD would need a spectral-normalised CNN); use metra, rsd or diayn, or "
                          "obs_type=state")
    if cfg.frame_stack > 16:
        raise ConfigError(f"frame_stack must be <= 16; got {cfg.frame_stack}")


#: Upper bounds of sizes that the memory estimate does not catch but that would make a run hang or crash
#: (building 100,000 tiny layers; tens of thousands of envs stepped in lockstep; a batched RSD generator
#: step per sample); each is far above every preset and every measured setting (docs/config.md).
SIZE_LIMITS = {
    "hidden_layers": 64,
    "trajectories_per_epoch": 4096,
    "max_path_length": 100_000,
    "population_size": 4096,
    "gen_value_samples": 4096,
    "skill_dim": 4096,
}
#: torch_threads may be at most this many times the machine's cores (more threads than that only contend,
#: and tens of thousands crash OpenMP: "libgomp: Thread creation failed").
THREADS_PER_CORE_LIMIT = 4


def max_torch_threads() -> int:
    """The largest ``torch_threads`` accepted on this machine."""
    return THREADS_PER_CORE_LIMIT * max(1, os.cpu_count() or 1)


def _validate_types(cfg: TrainConfig) -> None:
    for name in FIELD_NAMES:
        _check_type(name, getattr(cfg, name))


def _validate_ranges(cfg: TrainConfig) -> None:
    if not 0.0 <= cfg.gamma < 1.0:
        raise ConfigError(f"gamma must be in [0, 1); got {cfg.gamma!r}")
    if not 0.0 < cfg.tau <= 1.0:
        raise ConfigError(f"tau must be in (0, 1]; got {cfg.tau!r}")
    if not 0.0 <= cfg.min_weight_factor <= 1.0:
        raise ConfigError(f"min_weight_factor must be in [0, 1]; got {cfg.min_weight_factor!r}")
    if not 0.0 <= cfg.explore_uniform_fraction <= 1.0:
        raise ConfigError(f"explore_uniform_fraction must lie in [0, 1]; got {cfg.explore_uniform_fraction!r}")
    if cfg.skill_type == "discrete" and (cfg.explore_uniform_fraction != 0.0 or cfg.gen_regret_weight != 1.0):
        raise ConfigError("explore_uniform_fraction and gen_regret_weight act on the continuous generator only; "
                          "leave them at 0 and 1 with skill_type=discrete")
    if not 0.0 < cfg.gen_std_min <= cfg.gen_std_max:
        raise ConfigError(
            f"need 0 < gen_std_min <= gen_std_max; got gen_std_min={cfg.gen_std_min!r}, gen_std_max={cfg.gen_std_max!r}"
        )
    if not cfg.gen_std_min <= cfg.gen_init_std <= cfg.gen_std_max:
        raise ConfigError(
            f"gen_init_std={cfg.gen_init_std!r} must lie in [gen_std_min, gen_std_max] = "
            f"[{cfg.gen_std_min!r}, {cfg.gen_std_max!r}]"
        )
    protocols = [p.strip() for p in cfg.eval_protocols.split(",")]
    if not protocols or any(p not in COVER_PROTOCOLS for p in protocols) or len(set(protocols)) != len(protocols):
        raise ConfigError(
            f"eval_protocols must be a comma-separated list of distinct {', '.join(COVER_PROTOCOLS)}; "
            f"got {cfg.eval_protocols!r}"
        )
    if cfg.batch_size > cfg.buffer_size:
        raise ConfigError(f"batch_size ({cfg.batch_size}) must not exceed buffer_size ({cfg.buffer_size})")
    if cfg.min_buffer_size > cfg.buffer_size:
        raise ConfigError(
            f"min_buffer_size ({cfg.min_buffer_size}) must not exceed buffer_size ({cfg.buffer_size}): training would never start"
        )
    if cfg.skill_type == "discrete":
        if cfg.method == "dads":
            raise ConfigError("skill_type=discrete is not defined for dads (METRA's code runs DADS with continuous "
                              "skills only); give --set skill_type=continuous or pick another method")
        if cfg.skill_dim < 2:
            raise ConfigError(f"skill_type=discrete needs skill_dim >= 2 (one-hot skills); got {cfg.skill_dim}")
    if cfg.method == "rsd" and cfg.trajectories_per_epoch < 2:
        # The generator standardises the regret over the epoch's skills, which needs at least two.
        raise ConfigError(f"trajectories_per_epoch must be >= 2 for rsd; got {cfg.trajectories_per_epoch}")
    if cfg.method == "rsd" and cfg.population_size < 2:
        # A window of one would be emptied by the pop, leaving no p_win to train against.
        raise ConfigError(f"population_size must be >= 2 for rsd; got {cfg.population_size}")
    epoch_steps = cfg.max_path_length * cfg.trajectories_per_epoch
    if cfg.total_env_steps < epoch_steps:
        raise ConfigError(
            f"total_env_steps ({cfg.total_env_steps}) is shorter than one epoch "
            f"(max_path_length × trajectories_per_epoch = {epoch_steps})"
        )


def _check_device_name(device: str) -> None:
    head, _, index = device.partition(":")
    if device != "cpu" and (head != "cuda" or (index and not index.isdigit())):
        raise ConfigError(f"device must be cpu, cuda or cuda:N; got {device!r}")


def validate_renderer() -> None:
    """ConfigError unless offscreen rendering works here (pixel observations need it)."""
    from rsd.envs.kitchen import RendererUnavailable, check_pixel_renderer

    try:
        check_pixel_renderer()
    except RendererUnavailable as err:
        raise ConfigError(f"obs_type=pixels: {err}") from None


def validate_device(device: str) -> None:
    """ConfigError unless ``device`` is cpu, or a CUDA device that exists."""
    _check_device_name(device)
    if device == "cpu":
        return
    index = device.partition(":")[2]
    import torch  # only for a CUDA request: importing torch costs a second

    if not torch.cuda.is_available():
        raise ConfigError(f"device {device!r} requested but torch.cuda.is_available() is False (torch {torch.__version__})")
    if index and int(index) >= torch.cuda.device_count():
        raise ConfigError(f"device {device!r} requested but only {torch.cuda.device_count()} CUDA device(s) exist")


# ---------------------------------------------------------------- types, overrides, (de)serialisation


def _check_key(key: str) -> None:
    if key not in FIELD_DOCS:
        close = difflib.get_close_matches(key, FIELD_NAMES, n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ConfigError(f"unknown config key {key!r}{hint} (`rsd config show` lists every key)")


def _type_name(t: type) -> str:
    return {int: "an integer", float: "a number", str: "a string", bool: "a boolean"}[t]


def _check_type(name: str, value: Any) -> Any:
    """``value`` if it has ``name``'s type (an int is accepted, and converted, for a float field; None, for auto,
    by an auto field)."""
    expected = FIELD_TYPES[name]
    if value is None and name in AUTO_FIELDS:
        return None
    is_int = isinstance(value, int) and not isinstance(value, bool)
    if expected is bool:
        ok = isinstance(value, bool)
    elif expected is int:
        ok = is_int
    elif expected is float:
        ok = is_int or isinstance(value, float)
    else:
        ok = isinstance(value, str)
    if not ok:
        auto = " or None (auto)" if name in AUTO_FIELDS else ""
        raise ConfigError(f"{name} must be {_type_name(expected)}{auto}; got {value!r} ({type(value).__name__})")
    return float(value) if expected is float else value


_TRUE = ("true", "1", "yes", "on")
_FALSE = ("false", "0", "no", "off")


def parse_value(name: str, text: str) -> Any:
    """Parse the string ``text`` as the value of field ``name`` (ConfigError on an unknown key or bad value)."""
    _check_key(name)
    expected = FIELD_TYPES[name]
    if name in AUTO_FIELDS and text.strip().lower() == "auto":
        return None
    if expected is str:
        return text
    if expected is bool:
        if text.strip().lower() in _TRUE:
            return True
        if text.strip().lower() in _FALSE:
            return False
        raise ConfigError(f"{name} must be a boolean (true/false/1/0); got {text!r}")
    if expected is int:
        return _parse_int(name, text)
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"{name} must be a number; got {text!r}") from None


def _parse_int(name: str, text: str) -> int:
    """An integer, also written as ``3_000_000`` or ``3e6`` (but not ``2.5``)."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        as_float = float(text)
    except ValueError:
        raise ConfigError(f"{name} must be an integer; got {text!r}") from None
    if not math.isfinite(as_float) or as_float != int(as_float):
        raise ConfigError(f"{name} must be an integer; got {text!r}")
    return int(as_float)


def parse_override(item: str) -> tuple[str, Any]:
    """``"key=value"`` → ``(key, typed value)``."""
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"override {item!r} is not of the form key=value")
    if key == "preset":
        raise ConfigError("the preset cannot be overridden with --set; use --preset")
    return key, parse_value(key, text)


def apply_overrides(cfg: TrainConfig, items: list[str] | tuple[str, ...]) -> TrainConfig:
    """A copy of ``cfg`` with each ``"key=value"`` applied in order (a later one wins)."""
    changes = dict(parse_override(item) for item in items)
    return dataclasses.replace(cfg, **changes)


def to_dict(cfg: TrainConfig) -> dict[str, Any]:
    """The fields as a JSON-ready dict, in declaration order."""
    return {name: getattr(cfg, name) for name in FIELD_NAMES}


def from_dict(data: dict[str, Any]) -> TrainConfig:
    """TrainConfig from :func:`to_dict` output; unknown keys or wrong types raise ConfigError.

    Keys missing from ``data`` (a config written before a field existed) take the dataclass default, or the
    field's :data:`LEGACY_VALUES` entry where its default changed what a run does.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"a config must be a JSON object; got {type(data).__name__}")
    values = {k: v for k, v in LEGACY_VALUES.items() if k not in data}
    data = {k: None if k in LEGACY_AUTO_MARKERS and _same(v, LEGACY_AUTO_MARKERS[k]) else v for k, v in data.items()}
    if "kitchen_control" not in data and data.get("env") == "kitchen":
        values["kitchen_control"] = LEGACY_KITCHEN_CONTROL  # the only control before the field existed
    for key, value in data.items():
        _check_key(key)
        values[key] = _check_type(key, value)
    return TrainConfig(**values)


#: Fields added after runs were already being written, with the value that reproduces what such a run did:
#: :func:`from_dict` reads a config without the field with it, and the field enters :func:`config_hash` only
#: when it differs from it, so a run folder written before the field existed keeps its hash and behaviour.
LEGACY_VALUES: dict[str, Any] = {
    "bf16_paired_phi": False, "repr_step_scale": 1.0, "baseline_settings": "shared", "skill_type": "continuous",
    "obs_type": "state", "frame_stack": 3, "explore_uniform_fraction": 0.0, "gen_regret_weight": 1.0,
    "kitchen_control": "",  # (a kitchen folder reads LEGACY_KITCHEN_CONTROL instead: from_dict)
    "env_import": "", "compile_mode": "", "repr_direction": "goal",
}


#: The kitchen's control in a run folder written before ``kitchen_control`` existed; such a run hashes without
#: the field, so a kitchen run with this control keeps that hash.
LEGACY_KITCHEN_CONTROL = "joint_velocity"


#: Switches that only act under precision bf16, and the value an fp32 run hashes them as, so an fp32 run's hash
#: does not depend on them: the value an fp32 run had before the switch's default changed, or the switch's
#: :data:`LEGACY_VALUES` entry, which then keeps it out of the hash as for a run written before it existed.
BF16_ONLY_HASHED_AS: dict[str, Any] = {"bf16_representation": False, "bf16_paired_phi": False}


def hashed_fields() -> tuple[str, ...]:
    """The fields that must match between a checkpoint and the run resuming from it."""
    return tuple(n for n in FIELD_NAMES if n not in RESUME_MUTABLE_FIELDS)


def _same(value: Any, marker: Any) -> bool:
    """``value == marker`` for a JSON number (never for a boolean, which Python also compares equal to 0)."""
    return isinstance(value, int | float) and not isinstance(value, bool) and value == marker


def config_hash(cfg: TrainConfig) -> str:
    """sha256 (hex) of the resolved values of :func:`hashed_fields` (auto and explicit values hash alike)."""
    resolved = resolve(cfg)
    values = {name: getattr(resolved, name) for name in hashed_fields()}
    values.update({k: LEGACY_AUTO_MARKERS[k] for k, v in values.items() if k in LEGACY_AUTO_MARKERS and v is None})
    if resolved.precision == "fp32":  # bf16-only switches change nothing in an fp32 run
        values.update(BF16_ONLY_HASHED_AS)
    payload = {k: v for k, v in values.items() if k not in LEGACY_VALUES or v != LEGACY_VALUES[k]}
    if payload.get("kitchen_control") == LEGACY_KITCHEN_CONTROL:  # the kitchen's only control before the field
        del payload["kitchen_control"]
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def diff_configs(a: dict[str, Any] | TrainConfig, b: dict[str, Any] | TrainConfig, fields: tuple[str, ...] | None = None) -> dict[str, tuple[Any, Any]]:
    """``{field: (value in a, value in b)}`` for the (resolved) fields that differ."""
    ca = resolve(a if isinstance(a, TrainConfig) else from_dict(a))
    cb = resolve(b if isinstance(b, TrainConfig) else from_dict(b))
    names = fields if fields is not None else FIELD_NAMES
    return {n: (getattr(ca, n), getattr(cb, n)) for n in names if getattr(ca, n) != getattr(cb, n)}


# ---------------------------------------------------------------- documentation


def preset_default(preset: str, name: str) -> Any:
    """The value field ``name`` takes in ``preset`` before overrides and auto-resolution."""
    return PRESET_VALUES[preset].get(name, FIELD_DEFAULTS[name])


FIELD_DEFAULTS: dict[str, Any] = {f.name: f.default for f in FIELDS}


def _fmt(value: Any) -> str:
    if value is None:
        return "auto"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def describe_fields(preset: str = "cpu") -> str:
    """Every field, grouped, with its type, its value in ``preset`` and in the presets that differ (for --help)."""
    lines: list[str] = [f"defaults are those of the {preset} preset; other presets in parentheses where they differ", ""]
    for group, title in GROUP_TITLES.items():
        lines.append(f"{title}:")
        for name in FIELD_NAMES:
            if FIELD_GROUPS[name] != group:
                continue
            default = preset if name == "preset" else preset_default(preset, name)
            others = [
                f"{p}: {_fmt(preset_default(p, name))}"
                for p in PRESETS
                if name != "preset" and preset_default(p, name) != default
            ]
            extra = f"  ({', '.join(others)})" if others else ""
            lines.append(f"  {name} = {_fmt(default)}  [{FIELD_TYPES[name].__name__}]{extra}")
            lines.append(f"      {FIELD_DOCS[name]}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def format_config(cfg: TrainConfig) -> str:
    """The values of ``cfg`` with their docs, grouped (``rsd config show``)."""
    width = max(len(n) for n in FIELD_NAMES)
    lines: list[str] = []
    for group, title in GROUP_TITLES.items():
        lines.append(f"# {title}")
        for name in FIELD_NAMES:
            if FIELD_GROUPS[name] == group:
                lines.append(f"{name:<{width}} = {_fmt(getattr(cfg, name)):<16} # {FIELD_DOCS[name]}")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"
