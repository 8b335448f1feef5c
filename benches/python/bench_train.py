"""Training wall-clock cost against Stable-Baselines3's SAC.

Runs, in one process and on the same env, a few epochs of (a) SB3 SAC, (b) our METRA, (c) our RSD,
for every env × size × precision asked for, and prints one markdown table plus a line per target.

    python benches/python/bench_train.py [--envs pointmaze-large,antmaze-large] [--sizes cpu,paper]
        [--precisions fp32,bf16] [--methods sb3,metra,rsd] [--epochs 3] [--warmup 1] [--threads N]
        [--device cpu] [--json out.json] [--no-cover] [--cover-evals 3] [--cover-epochs 0 --cover-seeds 3]
        [--no-extend-rsd] [--set KEY=VALUE ...] [--quick]

What one "epoch" is, on both sides (numbers taken from our config so both agree): B = 16 envs × T = 300
steps = 4,800 env steps, then G = 150 gradient steps on minibatches of `batch_size`.

Sizes: `cpu` = our cpu preset (2×256, minibatch 256); `paper` = our paper preset (2×1024, minibatch
1024, the paper's generator weights). `--quick` replaces the sizes by a tiny one (2×32, minibatch 64,
16 × 50 steps, 10 gradient steps) and runs 1 warm-up + 1 timed epoch: a smoke check in seconds, its
numbers mean nothing.

How SB3 is made comparable
--------------------------
* Same env: 16 of our `rsd.envs.make_env(name, seed, max_episode_steps=T)` envs in a `DummyVecEnv`
  (each in SB3's `Monitor`, as `make_vec_env` does).
* Same input width: SAC sees no skill, so each env is wrapped in `SkillObs`, an ObservationWrapper that
  appends a fixed random skill (U[-1, 1]^d, d = our skill_dim, drawn once per env) to the observation.
  The networks then have exactly our input size obs_dim + d.
* Same networks: `net_arch=[w] * L` with our hidden_dim / hidden_layers, ReLU, twin critics.
* Same update ratio: `train_freq=(T, "step")` with 16 envs = 4,800 env steps per rollout, then
  `gradient_steps=G`, `batch_size` = ours, `learning_starts=0`.
* Same hyper-parameters where SB3 has them: `learning_rate` = our lr_q (our π, Q and α lrs are equal in
  every preset), `gamma`, `tau`, `ent_coef="auto_<alpha_init>"`, target entropy −A/2 · coef, replay
  capacity = our buffer_size.
* Timing: a SAC subclass times `collect_rollouts` (collect) and `train` (update); the replay buffer's
  `sample` is wrapped to split SB3's update into sample / SAC.
* Threads: `torch.set_num_threads(--threads)` before every run, both sides (default: all cores this process
  may use); our collector runs its 16-row policy calls on 1 thread by design (`rsd.envs.collect`), SB3 its
  `predict` calls on all of them.
* SB3 has no bf16 mode: every ratio, bf16 rows included, is ours ÷ SB3 **fp32** (same env & size).

Warm-up and statistics
----------------------
Both sides start with an empty buffer whose first epoch's collection (4,800 transitions) fills it past
one minibatch (our `min_buffer_size` is set to `batch_size`; SB3's `learning_starts=0`), so every epoch,
the first included, does all G gradient steps. The first `--warmup` epochs are dropped; the table shows
medians over the timed epochs, except RSD's generator, which is amortised: it works at stage
boundaries only (every stage_repeat·|P_z| epochs, 3 at the start of a run), so its column is the median
per-epoch generator time plus, for each timed boundary, its extra time divided by the epochs of the
stage it closes. If no boundary falls in the timed epochs, RSD runs on until one does (the first comes
at the 4th updating epoch; `--no-extend-rsd` turns this off and then the column is a plain mean).
This is the most expensive point of a run for the generator (stages grow to 3 × 20 epochs later).

Columns: env steps/s = B·T / collect; ms/grad step = (update time + amortised generator) / G with
update = sample + representation + SAC (SB3: its whole `train`); grad steps/s = 1 / that; s/epoch =
median(epoch − generator) + amortised generator; other = median of each epoch's time outside the
listed parts (buffer insertion, coverage bookkeeping, the ψ of the final states, ...); ratio = ours ÷ SB3-fp32 of
ms/grad step, epoch ratio the same for s/epoch; collect share = collect / s/epoch.

The RSD rows at a non-paper size also evaluate CoverCoords after their epochs (authors protocol, 100
trajectories, the mean over `--cover-evals` evaluation seeds, outside the timing; `--no-cover` skips it) for
the fp32-vs-bf16 band check. After only a few epochs CoverCoords is near its random-policy level, so that
check is a smoke test, not evidence. `--cover-epochs E` makes it a real check: for each env at a non-paper
size, RSD is trained (untimed, same config as the timed runs) for E epochs from `--cover-seeds` training
seeds (default 3) in each precision and evaluated the same way; the check compares the seed means, with a
band of max(4 cells, 15 % of fp32, 2 × the standard error of the difference).

Timing is wall clock (`time.perf_counter`); with `--device cuda` each epoch ends with a synchronise,
but the split of our parts is not synchronised (it is what the trainer's `time_*` metrics report).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from rsd.config import (
    ConfigError,
    apply_overrides,
    make_config,
    parse_override,
    resolve,
    validate,
)

SIZES = ("cpu", "paper")
METHODS = ("sb3", "metra", "rsd")
PRECISIONS = ("fp32", "bf16")
ENVS = ("pointmaze-large", "antmaze-large")
PARTS = ("collect", "sample", "repr", "sac", "generator")

#: Performance targets (ours ÷ SB3-fp32 of the time per gradient step; collection share of an epoch).
TARGET_RATIO = {("metra", "fp32"): 1.5, ("rsd", "fp32"): 1.6, ("metra", "bf16"): 1.0, ("rsd", "bf16"): 1.0}
TARGET_COLLECT_SHARE = 0.15
#: Two CoverCoords are in "the same band" when they differ by at most max(cells, fraction × fp32 value).
COVER_BAND_CELLS = 4
COVER_BAND_FRACTION = 0.15

QUICK_OVERRIDES = dict(hidden_dim=32, batch_size=64, max_path_length=50, grad_steps_per_epoch=10,
                       buffer_size=20_000, gen_steps=5, population_size=3, stage_repeat=1)


def default_threads() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def build_config(method: str, env: str, size: str, precision: str, threads: int, device: str, seed: int,
                 n_epochs: int, out: str, overrides_ours: tuple[str, ...] = ()) -> Any:
    """Our config for `size`; SB3 reads its sizes from the same object (method 'sb3' → a metra config).

    ``overrides_ours`` (``--set key=value``) apply to our methods only, after the benchmark's own settings.
    """
    preset = "cpu" if size in ("cpu", "quick") else "paper"
    overrides: dict[str, Any] = dict(QUICK_OVERRIDES) if size == "quick" else {}
    base = make_config(preset, "metra" if method == "sb3" else method, env, **overrides)
    cfg = make_config(preset, base.method, env, **overrides, out=out, seed=seed, device=device,
                      precision=precision, torch_threads=threads, eval_every=0, checkpoint_every=10**9,
                      min_buffer_size=base.batch_size,
                      total_env_steps=max(1, n_epochs) * base.trajectories_per_epoch * base.max_path_length)
    if method != "sb3":
        cfg = apply_overrides(cfg, list(overrides_ours))
    cfg = resolve(cfg)
    validate(cfg)
    return cfg


# ---------------------------------------------------------------- results


@dataclass
class Result:
    env: str
    size: str
    precision: str
    method: str
    threads: int
    steps_per_epoch: int
    grad_steps_per_epoch: int
    hidden: str
    batch_size: int
    #: per timed epoch: {"epoch", "collect", "sample", "repr", "sac", "generator", "update", "boundary", ...}
    epochs: list[dict[str, float]] = field(default_factory=list)
    warmup_epochs: list[dict[str, float]] = field(default_factory=list)
    summary: dict[str, float] = field(default_factory=dict)
    cover_coords: float | None = None
    cover_coords_each: list[int] | None = None
    notes: list[str] = field(default_factory=list)

    def summarise(self) -> None:
        rows = self.epochs
        if not rows:
            raise RuntimeError(f"{self.method} {self.env} {self.size} {self.precision}: no timed epochs")
        med = {p: statistics.median(r[p] for r in rows) for p in ("collect", "sample", "repr", "sac", "update")}
        normal = [r["generator"] for r in rows if not r.get("boundary")]
        boundaries = [r for r in rows if r.get("boundary")]
        base = statistics.median(normal) if normal else 0.0
        if boundaries:
            extra = sum(r["generator"] - base for r in boundaries)
            gen = base + extra / sum(r["stage_length"] for r in boundaries)
        else:
            gen = statistics.fmean(r["generator"] for r in rows)
        epoch = statistics.median(r["epoch"] - r["generator"] for r in rows) + gen
        per_grad = (med["update"] + gen) / self.grad_steps_per_epoch
        other = statistics.median(r["epoch"] - r["collect"] - r["update"] - r["generator"] for r in rows)
        self.summary = {
            **med, "generator": gen, "epoch": epoch, "other": other,
            "s_per_grad_step": per_grad, "grad_steps_per_s": 1.0 / per_grad,
            "env_steps_per_s": self.steps_per_epoch / med["collect"], "collect_share": med["collect"] / epoch,
            "timed_epochs": float(len(rows)), "boundaries": float(len(boundaries)),
            "generator_per_boundary": statistics.fmean(r["generator"] for r in boundaries) if boundaries else 0.0,
        }

    def key(self) -> tuple[str, str]:
        return self.env, self.size


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


# ---------------------------------------------------------------- ours


@contextmanager
def our_trainer(method: str, env: str, size: str, precision: str, seed: int, n_epochs: int,
                args: argparse.Namespace) -> Iterator[tuple[Any, Any]]:
    """(trainer, config) for one of our runs in a temporary run folder; the collector is closed on exit.

    The previous run's garbage is collected first, so two runs' buffers are not held at once."""
    from rsd.storage.runlog import RunDir
    from rsd.training.trainer import Trainer

    gc.collect()
    with tempfile.TemporaryDirectory(prefix="bench_train_") as out:
        cfg = build_config(method, env, size, precision, args.threads, args.device, seed, n_epochs, out,
                           tuple(args.set))
        torch.set_num_threads(args.threads)
        trainer = Trainer(cfg, RunDir.create(cfg))
        try:
            yield trainer, cfg
        finally:
            trainer.collector.close()


def check_losses(row: dict[str, float], where: str) -> None:
    """Refuse an epoch whose metrics row has a non-finite loss."""
    bad = [k for k, v in row.items() if k.startswith("loss") and not math.isfinite(float(v))]
    if bad:
        raise FloatingPointError(f"{where}: non-finite {bad[0]}")


def run_ours(method: str, env: str, size: str, precision: str, args: argparse.Namespace) -> Result:
    n_epochs = args.warmup + args.epochs
    with our_trainer(method, env, size, precision, args.seed, n_epochs, args) as (trainer, cfg):
        res = Result(env, size, precision, method, torch.get_num_threads(),
                     cfg.trajectories_per_epoch * cfg.max_path_length, cfg.grad_steps_per_epoch,
                     f"{cfg.hidden_layers}x{cfg.hidden_dim}", cfg.batch_size)
        gen = trainer.generator
        e = 0
        while True:
            timed = e >= args.warmup
            if e >= n_epochs:
                # RSD: keep going until a generator boundary has been timed (module docstring).
                extend = (gen is not None and timed and not args.no_extend_rsd
                          and not any(r["boundary"] for r in res.epochs) and e < n_epochs + 64)
                if not extend:
                    break
            stage_length = gen.stage_length if gen is not None else 0
            boundaries = gen.num_boundaries if gen is not None else 0
            _sync(args.device)
            t0 = time.perf_counter()
            row = trainer.run_epoch()
            trainer.epoch += 1
            _sync(args.device)
            dt = time.perf_counter() - t0
            check_losses(row, f"{method} {env} {size} {precision} at epoch {e}")
            if row["grad_steps"] != (e + 1) * cfg.grad_steps_per_epoch:
                raise RuntimeError(f"epoch {e} did {row['grad_steps']} gradient steps in total, expected "
                                   f"{(e + 1) * cfg.grad_steps_per_epoch} (buffer not ready?)")
            rec = {
                "index": float(e), "epoch": dt, "collect": row["time_collect"], "sample": row["time_sample"],
                "repr": row["time_representation"], "sac": row["time_sac"], "generator": row["time_generator"],
                "boundary": float(gen is not None and gen.num_boundaries > boundaries),
                "stage_length": float(stage_length),
            }
            rec["update"] = rec["sample"] + rec["repr"] + rec["sac"]
            (res.epochs if timed else res.warmup_epochs).append(rec)
            e += 1
        if e > n_epochs:
            res.notes.append(f"ran {e - n_epochs} extra epoch(s) to time a generator boundary")
        if method == "rsd" and size != "paper" and not args.no_cover and args.cover_epochs == 0:
            res.cover_coords, res.cover_coords_each = rsd_cover_coords(trainer, cfg, args.seed,
                                                                       args.cover_evals)
    res.summarise()
    return res


@dataclass
class BandRuns:
    """RSD trained, untimed, for ``epochs`` epochs from each of ``seeds``, and evaluated: the fp32-vs-bf16
    CoverCoords band check with ``--cover-epochs``. ``cover_coords[i]`` is training seed i's mean over the
    evaluation seeds, ``cover_coords_each[i]`` those evaluations."""

    env: str
    size: str
    precision: str
    epochs: int
    seeds: list[int]
    cover_coords: list[float] = field(default_factory=list)
    cover_coords_each: list[list[int]] = field(default_factory=list)

    @property
    def mean(self) -> float:
        return statistics.fmean(self.cover_coords)

    def key(self) -> tuple[str, str]:
        return self.env, self.size

    @staticmethod
    def of_timed_run(res: Result, seed: int) -> BandRuns:
        """A timed run's own evaluation as one training seed (the check without ``--cover-epochs``)."""
        if res.cover_coords is None or res.cover_coords_each is None:
            raise ValueError(f"{res.method} {res.env} {res.precision} was not evaluated")
        return BandRuns(res.env, res.size, res.precision, len(res.epochs) + len(res.warmup_epochs), [seed],
                        [res.cover_coords], [res.cover_coords_each])


def run_band(env: str, size: str, precision: str, args: argparse.Namespace) -> BandRuns:
    """``--cover-seeds`` RSD runs of ``--cover-epochs`` epochs (the timed runs' config, other seeds), each
    evaluated as :func:`rsd_cover_coords` does."""
    band = BandRuns(env, size, precision, args.cover_epochs, list(range(args.seed, args.seed + args.cover_seeds)))
    for seed in band.seeds:
        t0 = time.perf_counter()
        with our_trainer("rsd", env, size, precision, seed, args.cover_epochs, args) as (trainer, cfg):
            for e in range(args.cover_epochs):
                check_losses(trainer.run_epoch(), f"band run {env} {precision} seed {seed} at epoch {e}")
                trainer.epoch += 1
            mean, each = rsd_cover_coords(trainer, cfg, seed, args.cover_evals)
        band.cover_coords.append(mean)
        band.cover_coords_each.append(each)
        print(f"  band run {env} {size} {precision} rsd seed {seed}: {args.cover_epochs} epochs, CoverCoords "
              f"{mean:.1f} {each} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    return band


def band_check(fp32: BandRuns, bf16: BandRuns) -> dict[str, Any]:
    """The two precisions' seed means are in the same band when they differ by at most the larger of
    ``COVER_BAND_CELLS``, ``COVER_BAND_FRACTION`` of the fp32 mean and (with ≥ 2 seeds each) twice the standard
    error of the difference of the means — the scatter between training seeds is itself several cells."""
    n_a, n_b = len(fp32.cover_coords), len(bf16.cover_coords)
    se = (math.sqrt(statistics.variance(fp32.cover_coords) / n_a + statistics.variance(bf16.cover_coords) / n_b)
          if n_a >= 2 and n_b >= 2 else 0.0)
    band = max(COVER_BAND_CELLS, COVER_BAND_FRACTION * fp32.mean, 2.0 * se)
    diff = bf16.mean - fp32.mean

    def seeds(b: BandRuns) -> str:
        return ", ".join(f"{v:.1f}" for v in b.cover_coords)

    epochs = f"{fp32.epochs} epoch{'' if fp32.epochs == 1 else 's'}"
    return dict(target="RSD CoverCoords bf16 in the fp32 band", where=f"{fp32.env}, {fp32.size}",
                met=abs(diff) <= band, value=bf16.mean, limit=band,
                text=f"after {epochs}, seeds {fp32.seeds}: fp32 {fp32.mean:.1f} [{seeds(fp32)}], bf16 "
                     f"{bf16.mean:.1f} [{seeds(bf16)}] (each seed the mean of "
                     f"{len(fp32.cover_coords_each[0])} evaluations); difference {diff:+.1f}, band ±{band:.1f} cells "
                     f"= max({COVER_BAND_CELLS}, {100 * COVER_BAND_FRACTION:.0f} % of fp32, 2 × SE {se:.1f})")


def rsd_cover_coords(trainer: Any, cfg: Any, seed: int, evaluations: int) -> tuple[float, list[int]]:
    """Mean CoverCoords (authors protocol: 100 trajectories, skills ~ U[-1, 1]^d) of the trained policy over
    ``evaluations`` evaluation seeds, and each one; on its own seeded envs inside a forked torch RNG, outside
    the timing. One evaluation of a fixed policy scatters by several cells, hence the mean."""
    from rsd.evaluation.cover import cover_coords
    from rsd.envs.collect import Collector

    devices = [trainer.device] if trainer.device.type == "cuda" else []
    values = []
    for k in range(evaluations):
        eval_seed = 10_000 + seed + 1_000 * k
        with torch.random.fork_rng(devices=devices), Collector.make(
            cfg.env, cfg.trajectories_per_epoch, seed=eval_seed, max_episode_steps=cfg.max_path_length,
            device=trainer.device,
        ) as collector:
            values.append(int(cover_coords(collector, trainer.agent.act, trainer.skill_dim, seed=eval_seed).cover_coords))
    return sum(values) / len(values), values


# ---------------------------------------------------------------- SB3


def check_sb3_shapes(model: Any, in_dim: int, action_dim: int, cfg: Any) -> None:
    """SB3's actor and each critic must be [in] → hidden_layers × hidden_dim (ReLU) → out, like ours."""
    def linears(module: torch.nn.Module) -> list[torch.nn.Linear]:
        return [m for m in module.modules() if isinstance(m, torch.nn.Linear)]

    actor = linears(model.actor.latent_pi)
    critics = [linears(q) for q in model.critic.q_networks]
    want_hidden = [cfg.hidden_dim] * cfg.hidden_layers
    problems = []
    if [m.out_features for m in actor] != want_hidden or actor[0].in_features != in_dim:
        problems.append(f"actor {[(m.in_features, m.out_features) for m in actor]}")
    for q in critics:
        if [m.out_features for m in q] != want_hidden + [1] or q[0].in_features != in_dim + action_dim:
            problems.append(f"critic {[(m.in_features, m.out_features) for m in q]}")
    if len(critics) != 2:
        problems.append(f"{len(critics)} critics")
    if problems:
        raise RuntimeError(f"SB3 networks differ from ours (in {in_dim}, hidden {want_hidden}): {problems}")


def run_sb3(env: str, size: str, args: argparse.Namespace) -> Result:
    import gymnasium
    from stable_baselines3 import SAC
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rsd.envs import make_env

    class SkillObs(gymnasium.ObservationWrapper):
        """Appends a fixed skill vector to every observation, so SAC's input width equals ours (obs + d)."""

        def __init__(self, inner: gymnasium.Env, skill: np.ndarray) -> None:
            super().__init__(inner)
            self.skill = np.asarray(skill, np.float32)
            space: Any = inner.observation_space
            low = np.concatenate([space.low.astype(np.float32), -np.ones_like(self.skill)])
            high = np.concatenate([space.high.astype(np.float32), np.ones_like(self.skill)])
            self.observation_space = gymnasium.spaces.Box(low, high, dtype=np.float32)

        def observation(self, observation: np.ndarray) -> np.ndarray:
            return np.concatenate([np.asarray(observation, np.float32), self.skill])

    class TimedSAC(SAC):
        """SB3's SAC with collect_rollouts / train / replay sampling timed (learn() itself untouched)."""

        def _bench_reset(self) -> None:
            self.bench_starts: list[float] = []
            self.bench_collect: list[float] = []
            self.bench_train: list[float] = []
            self.bench_sample: list[float] = []
            self._bench_sample_acc = 0.0
            buffer: Any = self.replay_buffer
            sample = buffer.sample

            def timed_sample(*a: Any, **k: Any) -> Any:
                t = time.perf_counter()
                out = sample(*a, **k)
                self._bench_sample_acc += time.perf_counter() - t
                return out

            buffer.sample = timed_sample

        def collect_rollouts(self, *a: Any, **k: Any) -> Any:
            _sync(args.device)
            t = time.perf_counter()
            self.bench_starts.append(t)
            out = super().collect_rollouts(*a, **k)
            self.bench_collect.append(time.perf_counter() - t)
            return out

        def train(self, gradient_steps: int, batch_size: int = 64) -> None:
            self._bench_sample_acc = 0.0
            t = time.perf_counter()
            super().train(gradient_steps, batch_size)
            _sync(args.device)
            self.bench_train.append(time.perf_counter() - t)
            self.bench_sample.append(self._bench_sample_acc)
            self.bench_grad_steps = gradient_steps

    n_epochs = args.warmup + args.epochs
    with tempfile.TemporaryDirectory(prefix="bench_train_") as out:
        cfg = build_config("sb3", env, size, "fp32", args.threads, args.device, args.seed, n_epochs, out)
    torch.set_num_threads(args.threads)
    n_envs, horizon = cfg.trajectories_per_epoch, cfg.max_path_length
    skill_rng = np.random.default_rng(args.seed)
    skills = skill_rng.uniform(-1.0, 1.0, (n_envs, cfg.skill_dim)).astype(np.float32)

    def env_fn(b: int) -> Any:
        return lambda: SkillObs(Monitor(make_env(env, seed=args.seed * 1000 + b, max_episode_steps=horizon)),
                                skills[b])

    vec = DummyVecEnv([env_fn(b) for b in range(n_envs)])
    action_dim = int(np.prod(vec.action_space.shape or ()))
    in_dim = int((vec.observation_space.shape or (0,))[0])
    model = TimedSAC(
        "MlpPolicy", vec, learning_rate=cfg.lr_q, buffer_size=cfg.buffer_size, learning_starts=0,
        batch_size=cfg.batch_size, tau=cfg.tau, gamma=cfg.gamma, train_freq=(horizon, "step"),
        gradient_steps=cfg.grad_steps_per_epoch, ent_coef=f"auto_{cfg.alpha_init}",
        target_entropy=-action_dim / 2.0 * cfg.target_entropy_coef,
        policy_kwargs=dict(net_arch=[cfg.hidden_dim] * cfg.hidden_layers, activation_fn=torch.nn.ReLU),
        device=args.device, seed=args.seed, verbose=0,
    )
    model._bench_reset()
    check_sb3_shapes(model, in_dim, action_dim, cfg)
    res = Result(env, size, "fp32", "sb3", torch.get_num_threads(), n_envs * horizon, cfg.grad_steps_per_epoch,
                 f"{cfg.hidden_layers}x{cfg.hidden_dim}", cfg.batch_size)
    model.learn(total_timesteps=n_epochs * n_envs * horizon, log_interval=10**9, progress_bar=False)
    t_end = time.perf_counter()
    vec.close()
    if len(model.bench_collect) != n_epochs or len(model.bench_train) != n_epochs:
        raise RuntimeError(f"SB3 ran {len(model.bench_collect)} rollouts and {len(model.bench_train)} trainings, "
                           f"expected {n_epochs} of each")
    if model.bench_grad_steps != cfg.grad_steps_per_epoch:
        raise RuntimeError(f"SB3 did {model.bench_grad_steps} gradient steps per rollout, expected "
                           f"{cfg.grad_steps_per_epoch}")
    starts = model.bench_starts + [t_end]
    for e in range(n_epochs):
        train, sample = model.bench_train[e], model.bench_sample[e]
        rec = {"index": float(e), "epoch": starts[e + 1] - starts[e], "collect": model.bench_collect[e],
               "sample": sample, "repr": 0.0, "sac": train - sample, "generator": 0.0, "update": train,
               "boundary": 0.0, "stage_length": 0.0}
        (res.epochs if e >= args.warmup else res.warmup_epochs).append(rec)
    del model
    gc.collect()
    res.summarise()
    return res


# ---------------------------------------------------------------- report


def ratio(res: Result, results: list[Result], what: str = "s_per_grad_step") -> float | None:
    ref = next((r for r in results if r.method == "sb3" and r.key() == res.key()), None)
    return None if ref is None else res.summary[what] / ref.summary[what]


def table(results: list[Result]) -> str:
    head = ["env", "size", "precision", "method", "env steps/s", "grad steps/s", "s/epoch", "collect", "sample",
            "repr", "sac", "generator", "other", "ms/grad step", "ratio vs SB3 fp32", "epoch ratio",
            "collect share"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        s = r.summary
        rat, erat = ratio(r, results), ratio(r, results, "epoch")
        cells = [r.env, f"{r.size} ({r.hidden}, mb {r.batch_size})", r.precision, r.method,
                 f"{s['env_steps_per_s']:.0f}", f"{s['grad_steps_per_s']:.1f}", f"{s['epoch']:.3f}",
                 *(f"{s[p]:.3f}" for p in PARTS), f"{s['other']:.3f}", f"{1e3 * s['s_per_grad_step']:.2f}",
                 "—" if rat is None else f"{rat:.2f}×", "—" if erat is None else f"{erat:.2f}×",
                 f"{100 * s['collect_share']:.1f} %"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def targets(results: list[Result], bands: list[BandRuns] | None = None, seed: int = 0) -> list[dict[str, Any]]:
    """One dict per target line; ``seed`` is the timed runs' (for their smoke band check)."""
    out: list[dict[str, Any]] = []
    for r in results:
        if r.method == "sb3":
            continue
        where = f"{r.env}, {r.size}"
        limit = TARGET_RATIO.get((r.method, r.precision))
        rat = ratio(r, results)
        ref = next((x for x in results if x.method == "sb3" and x.key() == r.key()), None)
        if limit is not None:
            what = f"{r.method.upper()} {r.precision} s/grad step ≤ {limit}× SB3 fp32"
            if r.method == "rsd":
                what += " (generator amortised)"
            if rat is None or ref is None:
                out.append(dict(target=what, where=where, met=None, text="n/a (SB3 not run)"))
            else:
                out.append(dict(target=what, where=where, met=rat <= limit, value=rat, limit=limit,
                                text=f"{rat:.2f}× ({1e3 * r.summary['s_per_grad_step']:.2f} ms vs SB3 "
                                     f"{1e3 * ref.summary['s_per_grad_step']:.2f} ms)"))
        if r.env == "pointmaze-large" and r.size == "cpu":
            share = r.summary["collect_share"]
            out.append(dict(target=f"{r.method.upper()} {r.precision} collect < {100 * TARGET_COLLECT_SHARE:.0f} % "
                                   "of an epoch", where=where, met=share < TARGET_COLLECT_SHARE, value=share,
                            limit=TARGET_COLLECT_SHARE,
                            text=f"{100 * share:.1f} % ({r.summary['collect']:.3f} s of {r.summary['epoch']:.3f} s)"))
    for r in results:
        if r.method != "rsd" or r.precision != "fp32" or r.cover_coords is None:
            continue
        other = next((x for x in results if x.method == "rsd" and x.precision == "bf16" and x.key() == r.key()
                      and x.cover_coords is not None), None)
        if other is None:
            continue
        # each timed run as a single training seed: the check without --cover-epochs (a smoke test)
        out.append(band_check(BandRuns.of_timed_run(r, seed), BandRuns.of_timed_run(other, seed)))
    for b in bands or []:
        if b.precision != "fp32":
            continue
        other = next((x for x in bands or [] if x.precision == "bf16" and x.key() == b.key()), None)
        if other is not None:
            out.append(band_check(b, other))
    return out


def _csv(text: str, valid: tuple[str, ...], what: str) -> list[str]:
    items = [x.strip() for x in text.split(",") if x.strip()]
    bad = [x for x in items if x not in valid]
    if bad or not items:
        raise SystemExit(f"--{what}: unknown {bad or 'empty list'}; choose from {', '.join(valid)}")
    return items


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", default=",".join(ENVS))
    ap.add_argument("--sizes", default=",".join(SIZES))
    ap.add_argument("--precisions", default=",".join(PRECISIONS))
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--epochs", type=int, default=3, help="timed epochs per run (after the warm-up)")
    ap.add_argument("--warmup", type=int, default=1, help="first epochs left out of the statistics")
    ap.add_argument("--threads", type=int, default=default_threads(),
                    help="torch.set_num_threads for both sides (default: all cores of this process)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the raw numbers (every epoch, the summaries, the targets) here")
    ap.add_argument("--no-cover", action="store_true", help="skip RSD's CoverCoords evaluation")
    ap.add_argument("--cover-evals", type=int, default=3,
                    help="evaluation seeds averaged for RSD's CoverCoords band check (default 3)")
    ap.add_argument("--cover-epochs", type=int, default=0,
                    help="> 0: the band check trains separate, untimed RSD runs of this many epochs (--cover-seeds "
                         "training seeds per precision) instead of evaluating the timed runs")
    ap.add_argument("--cover-seeds", type=int, default=3,
                    help="training seeds per precision for the --cover-epochs band runs (default 3)")
    ap.add_argument("--no-extend-rsd", action="store_true",
                    help="do not run RSD past --epochs to time a generator boundary")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="config overrides for our methods (not SB3), e.g. bf16_paired_phi=false")
    ap.add_argument("--quick", action="store_true",
                    help="tiny networks and paths, 1 warm-up + 1 timed epoch: a smoke check in seconds")
    args = ap.parse_args(argv)
    from rsd.envs import ENV_NAMES

    envs = _csv(args.envs, tuple(ENV_NAMES), "envs")
    sizes = ["quick"] if args.quick else _csv(args.sizes, SIZES, "sizes")
    precisions = _csv(args.precisions, PRECISIONS, "precisions")
    methods = _csv(args.methods, METHODS, "methods")
    if args.quick:
        args.epochs, args.warmup = 1, 1
    if (args.epochs < 1 or args.warmup < 0 or args.threads < 1 or args.cover_evals < 1 or args.cover_epochs < 0
            or args.cover_seeds < 1):
        raise SystemExit("need --epochs >= 1, --warmup >= 0, --threads >= 1, --cover-evals >= 1, "
                         "--cover-epochs >= 0, --cover-seeds >= 1")
    try:
        for item in args.set:
            parse_override(item)
    except ConfigError as e:
        raise SystemExit(f"--set: {e}") from None
    torch.set_num_threads(args.threads)
    sb3_version = None
    if "sb3" in methods:
        try:
            import stable_baselines3
        except ImportError:
            raise SystemExit("stable_baselines3 is not installed: pip install -e '.[bench]' "
                             "(or leave sb3 out of --methods)") from None
        sb3_version = stable_baselines3.__version__

    print(f"torch {torch.__version__}, SB3 {sb3_version}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cpus, torch threads {args.threads} (both sides), device {args.device}; "
          f"{args.warmup} warm-up + {args.epochs} timed epoch(s) per run"
          + (f"; ours with {' '.join(args.set)}" if args.set else ""), flush=True)
    results: list[Result] = []
    for env in envs:
        for size in sizes:
            runs = [("sb3", "fp32")] if "sb3" in methods else []
            runs += [(m, p) for m in methods if m != "sb3" for p in precisions]
            for method, precision in runs:
                t0 = time.perf_counter()
                res = (run_sb3(env, size, args) if method == "sb3"
                       else run_ours(method, env, size, precision, args))
                results.append(res)
                note = f"; {'; '.join(res.notes)}" if res.notes else ""
                cover = f", CoverCoords {res.cover_coords:.1f}" if res.cover_coords is not None else ""
                print(f"  {env} {size} {precision} {method}: {res.summary['epoch']:.3f} s/epoch, "
                      f"{1e3 * res.summary['s_per_grad_step']:.2f} ms/grad step{cover} "
                      f"({time.perf_counter() - t0:.0f} s{note})", file=sys.stderr, flush=True)

    bands: list[BandRuns] = []
    if args.cover_epochs > 0 and not args.no_cover and "rsd" in methods and set(precisions) == {"fp32", "bf16"}:
        bands = [run_band(env, size, precision, args)
                 for env in envs for size in sizes if size != "paper" for precision in ("fp32", "bf16")]
    elif args.cover_epochs > 0:
        print("--cover-epochs: no band runs (they need rsd in --methods, both precisions and no --no-cover)",
              file=sys.stderr, flush=True)

    steps = results[0].steps_per_epoch if results else 0
    print(f"\nPer epoch: {steps} env steps + {results[0].grad_steps_per_epoch if results else 0} gradient steps; "
          "seconds are medians over the timed epochs (RSD's generator amortised over its stage); "
          "ratios are ours ÷ SB3 fp32 on the same env & size (SB3 has no bf16 mode, so bf16 rows compare "
          "ours-bf16 with SB3-fp32).\n")
    print(table(results))
    print()
    checks = targets(results, bands, args.seed)
    for c in checks:
        verdict = "n/a" if c["met"] is None else ("met" if c["met"] else "NOT met")
        print(f"target [{c['where']}] {c['target']}: {c['text']} — {verdict}")
    if args.quick:
        print("(--quick: tiny sizes, the numbers say nothing about the targets)")
    if args.json:
        payload = {
            "meta": {"torch": torch.__version__, "sb3": sb3_version, "threads": args.threads, "device": args.device,
                     "cpus": os.cpu_count(), "epochs": args.epochs, "warmup": args.warmup, "quick": args.quick,
                     "argv": sys.argv[1:]},
            "results": [dict(r.__dict__, ratio=ratio(r, results), epoch_ratio=ratio(r, results, "epoch"))
                        for r in results],
            "bands": [dict(b.__dict__, mean=b.mean) for b in bands],
            "targets": checks,
        }
        with open(args.json, "w") as f:
            json.dump(payload, f, indent=2)
        print(f"raw numbers written to {args.json}")


if __name__ == "__main__":
    main()
