"""The prepared check of the CUDA path: one script, one line per check, on one GPU in a few minutes.

    python benches/gpu_check.py                      # on the first CUDA device, the paper-size timings included
    python benches/gpu_check.py --device cpu --tiny  # the same checks on the CPU at tiny sizes (CI runs this)

Each line reads ``ok`` or ``FAIL``, the check's name, what it measured and its seconds; the exit code is the
number of failed checks (0: the path works). The checks:

* ``train/METHOD/PRECISION``: a tiny run of each method trains on the device in fp32 and bf16, every logged
  loss finite; ``train/metra/compiled`` the same with ``compile_mode=default`` (``torch.compile``).
* ``resume``: a METRA run trained 4 epochs at once and one trained 2 + 2 epochs with a resume in between log
  the same metrics (bit for bit on the CPU; on a GPU within 1e-3 relative, as cuBLAS may pick other kernels).
* ``seeds``: two seeds trained together (``rsd train --seeds``) on the device.
* ``eval``, ``video``, ``load``: `rsd eval`, `rsd video` and `rsd.load(...).act` on the device-trained run.
* ``agreement/METHOD``: one representation step (φ/λ update, then the rewards; DADS's rewards, drawn from the
  device's RNG, only on the CPU) from the same weights and batch
  on the CPU and on the device, within 1e-3 relative of each quantity's scale (TF32 off; with ``--device cpu``
  both sides run on the CPU, which checks the check).
* ``step/PRECISION``: milliseconds per gradient step (representation + SAC) of METRA at the paper's size (2×1024,
  minibatch 1024; ``--tiny``: 2×32, minibatch 64) in fp32, TF32 (CUDA only) and bf16, the median of 20 timed
  steps after 5 warm-up steps, with a device synchronisation around each; ``step/fp32/compiled`` with the
  networks compiled (``compile_mode=default``), and on CUDA ``step/fp32/cuda-graphs`` with
  ``compile_mode=reduce-overhead`` (CUDA graphs). The warm-up steps hold the compilation.
* ``h2d/minibatch``: microseconds to put a sampled minibatch on the device, six copies from pageable memory
  against the one packed pinned copy training uses on CUDA.
* ``collect/threads``: env steps/s of the batched collector on antmaze-large at 1, 2, 4, … MuJoCo threads up to
  the usable cores, beside the default thread count (one per env up to the cores).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Callable
from pathlib import Path

import numpy as np
import polars as pl
import torch

import rsd
from rsd.agent import build_agent
from rsd.batch import Batch
from rsd.config import make_config, resolve
from rsd.training.trainer import train
from rsd.training.vectorised import train_seeds

METHODS = ("rsd", "metra", "lsd", "diayn", "dads")
TINY_RUN = dict(trajectories_per_epoch=4, max_path_length=50, min_buffer_size=200, buffer_size=5_000, batch_size=32,
                hidden_dim=32, grad_steps_per_epoch=4, population_size=3, gen_steps=5, stage_repeat=1,
                checkpoint_every=2, eval_every=0, torch_threads=0)


class Checks:
    def __init__(self) -> None:
        self.failed = 0

    def run(self, name: str, check: Callable[[], str]) -> None:
        t0 = time.perf_counter()
        try:
            detail, ok = check(), True
        except Exception as e:  # a check that raises has failed; its reason is the line
            detail, ok = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}", False
            traceback.print_exc(file=sys.stderr)
        self.failed += not ok
        print(f"{'ok  ' if ok else 'FAIL'} {name}: {detail} ({time.perf_counter() - t0:.1f} s)", flush=True)


def tiny(method: str, out: Path, device: str, epochs: int = 2, **extra):
    fields = {**TINY_RUN, **extra}
    return make_config("cpu", method, "pointmaze-large", out=str(out), device=device,
                       total_env_steps=epochs * 4 * 50, **fields)


def losses(run: Path) -> dict[str, list[float]]:
    frame = pl.read_parquet(run / "metrics.parquet")
    return {c: frame[c].to_list() for c in frame.columns if c.startswith("loss_")}


def check_train(method: str, precision: str, out: Path, device: str, compile_mode: str = "") -> str:
    run = train(tiny(method, out, device, precision=precision, compile_mode=compile_mode))
    values = [v for col in losses(run).values() for v in col if v is not None]
    if not values or not all(math.isfinite(v) for v in values):
        raise AssertionError(f"non-finite or missing losses in {run}")
    return f"{len(values)} loss values finite"


def check_resume(out: Path, device: str) -> str:
    whole = train(tiny("metra", out / "whole", device, epochs=4))
    part = train(tiny("metra", out / "parts", device, epochs=2))
    train(tiny("metra", out / "parts", device, epochs=4), resume_dir=part)
    a, b = losses(whole), losses(part)
    worst = 0.0
    for name in a:
        x, y = np.asarray(a[name], float), np.asarray(b[name], float)
        both = ~np.isnan(x)
        scale = max(float(np.abs(x[both]).max(initial=0.0)), 1e-30)
        worst = max(worst, float(np.abs(x[both] - y[both]).max(initial=0.0)) / scale)
    limit = 0.0 if device == "cpu" else 1e-3
    if worst > limit:
        raise AssertionError(f"resumed run differs: {worst:.2e} of scale (allowed {limit:g})")
    return "identical to the uninterrupted run" if worst == 0 else f"within {worst:.1e} of the uninterrupted run"


def check_seeds(out: Path, device: str) -> str:
    cfg = tiny("metra", out, device)
    runs = train_seeds([dataclasses.replace(cfg, seed=s) for s in (0, 1)], report=lambda line: None)
    return f"{len(runs)} seeds trained together"


def cli(*args: str) -> str:
    done = subprocess.run([sys.executable, "-m", "rsd", *args], capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise AssertionError(f"rsd {args[0]} exited {done.returncode}: {done.stderr.strip().splitlines()[-1:]}")
    return done.stdout.strip().splitlines()[-1] if done.stdout.strip() else "exit 0"


def check_load(run: Path, device: str) -> str:
    agent = rsd.load(run, device=device)
    action = agent.act(np.zeros(agent.obs_dim, np.float32), agent.sample_skills(1, seed=0)[0])
    if action.shape != (agent.action_dim,) or not np.isfinite(action).all():
        raise AssertionError(f"bad action {action!r}")
    return f"rsd.load on {agent.device}, act -> {action.shape}"


def _batch(cfg, obs_dim: int, action_dim: int, n: int, device: str) -> Batch:
    rng = np.random.default_rng(0)
    skills = rng.uniform(-1, 1, (n, cfg.skill_dim)).astype(np.float32)
    if cfg.skill_type == "discrete":
        skills = np.eye(cfg.skill_dim, dtype=np.float32)[rng.integers(0, cfg.skill_dim, n)]
    arrays = {"obs": rng.normal(size=(n, obs_dim)), "next_obs": rng.normal(size=(n, obs_dim)),
              "actions": rng.uniform(-1, 1, (n, action_dim)), "skills": skills,
              "s0": rng.normal(size=(n, obs_dim)), "dones": np.zeros(n)}
    return Batch.from_numpy({k: np.asarray(v, np.float32) for k, v in arrays.items()}, torch.device(device))


def check_agreement(method: str, device: str) -> str:
    if device.startswith("cuda"):
        torch.backends.cuda.matmul.allow_tf32 = False
    cfg = resolve(make_config("cpu", method, "pointmaze-large", hidden_dim=64, batch_size=64))
    torch.manual_seed(0)
    reference, _, _ = build_agent(cfg, 4, 2, "cpu")
    results = []
    for where in ("cpu", device):  # the same weights and batch on both
        m, _, _ = build_agent(cfg, 4, 2, where)
        m.load_state_dict(reference.state_dict())
        batch = _batch(cfg, 4, 2, cfg.batch_size, where)
        torch.manual_seed(1)
        metrics = m.update_representation(batch)
        results.append((metrics, m.rewards(batch).float().cpu().numpy()))
    (ma, ra), (mb, rb) = results
    # DADS's reward draws alternative skills from the device's RNG, which differs between devices: its
    # representation step is compared, its reward only where both sides ran on the CPU.
    compare_rewards = method != "dads" or device == "cpu"
    worst = float(np.abs(ra - rb).max()) / max(float(np.abs(ra).max()), 1e-30) if compare_rewards else 0.0
    for k in ma:
        worst = max(worst, abs(ma[k] - mb[k]) / max(abs(ma[k]), 1e-30))
    if worst > 1e-3:
        raise AssertionError(f"CPU and {device} differ by {worst:.2e} of scale")
    return f"CPU and {device} agree within {worst:.1e}" + (" (the device is the CPU)" if device == "cpu" else "")


def ms_per_step(device: str, precision: str, tiny_sizes: bool, tf32: bool = False, compile_mode: str = "") -> str:
    sizes = dict(hidden_dim=32, batch_size=64) if tiny_sizes else {}
    cfg = resolve(make_config("paper", "metra", "antmaze-large", precision=precision, device=device,
                              compile_mode=compile_mode, **sizes))
    if device.startswith("cuda"):
        torch.backends.cuda.matmul.allow_tf32 = tf32
        torch.backends.cudnn.allow_tf32 = tf32
    obs_dim, action_dim = 29, 8
    method, sac, _ = build_agent(cfg, obs_dim, action_dim, device)
    batch = _batch(cfg, obs_dim, action_dim, cfg.batch_size, device)

    def sync() -> None:
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    times = []
    for i in range(25):
        sync()
        t0 = time.perf_counter()
        method.update_representation(batch)
        sac.update(batch, method.rewards(batch))
        sync()
        if i >= 5:
            times.append(time.perf_counter() - t0)
    if device.startswith("cuda"):
        torch.backends.cuda.matmul.allow_tf32 = False
    compiled = f", compile_mode={compile_mode}" if compile_mode else ""
    return f"{statistics.median(times) * 1e3:.2f} ms per gradient step ({cfg.hidden_layers}×{cfg.hidden_dim}, " \
           f"minibatch {cfg.batch_size}{compiled}, median of {len(times)})"


def h2d_copies(device: str, tiny_sizes: bool) -> str:
    """Microseconds to put one sampled minibatch (antmaze sizes; 1024 rows, ``--tiny`` 64) on the device: six
    copies from pageable memory against one copy from a packed pinned buffer (``Batch.from_numpy``'s default
    on CUDA), the median of 50 after 5 warm-up copies, synchronised."""
    from rsd._core import TransitionBuffer

    n = 64 if tiny_sizes else 1024
    buffer = TransitionBuffer(100_000, 29, 8, 4)
    rng = np.random.default_rng(0)
    for _ in range(4):
        obs = rng.standard_normal((16, 300, 29)).astype(np.float32)
        dones = np.zeros((16, 300), np.float32)
        dones[:, -1] = 1.0
        buffer.add_paths(obs, obs, rng.uniform(-1, 1, (16, 300, 8)).astype(np.float32),
                         rng.standard_normal((16, 4)).astype(np.float32), dones)

    def median_us(staged: bool) -> float:
        times = []
        for i in range(55):
            sample = buffer.sample(n)
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            Batch.from_numpy(sample, device, staged=staged)
            if device.startswith("cuda"):
                torch.cuda.synchronize()
            if i >= 5:
                times.append(time.perf_counter() - t0)
        return statistics.median(times) * 1e6

    plain, staged = median_us(False), median_us(True)
    packed = "one packed pinned copy" if device.startswith("cuda") else "one packed copy (pinned on CUDA only)"
    return f"{n}-row minibatch to {device}: six pageable copies {plain:.0f} µs, {packed} {staged:.0f} µs"


def collect_threads(tiny_sizes: bool) -> str:
    """Env steps/s of the batched MuJoCo collector on antmaze-large (16 envs, uniform-random actions) at 1, 2, 4,
    … MuJoCo threads up to the usable cores: how collection scales on this machine, against the default."""
    from rsd.cli.smoke import UniformRandomPolicy
    from rsd.envs.collect import Collector, default_threads, usable_cores

    steps = 20 if tiny_sizes else 300
    counts = [n for n in (1, 2, 4, 8, 16, 32, 64) if n <= usable_cores()]
    rates = []
    skills = np.zeros((16, 4), np.float32)
    for n in counts:
        with Collector.make("antmaze-large", 16, seed=0, threads=n, max_episode_steps=steps) as collector:
            policy = UniformRandomPolicy(collector.action_dim, seed=0)
            collector.collect(policy, skills)  # warm-up
            t0 = time.perf_counter()
            collector.collect(policy, skills)
            rates.append(16 * steps / (time.perf_counter() - t0))
    table = ", ".join(f"{n}: {r:,.0f}" for n, r in zip(counts, rates))
    return f"env steps/s by MuJoCo threads {table} (default here: {default_threads('antmaze-large')})"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda", help="the device to check (default cuda)")
    p.add_argument("--tiny", action="store_true", help="tiny sizes for the timings (for the CPU and CI)")
    p.add_argument("--methods", default=",".join(METHODS))
    args = p.parse_args()
    device = args.device
    if device.startswith("cuda") and not torch.cuda.is_available():
        print(f"FAIL setup: --device {device} but torch.cuda.is_available() is False (torch {torch.__version__})")
        return 1
    methods = [m for m in args.methods.split(",") if m]
    print(f"rsd {rsd.__version__ if hasattr(rsd, '__version__') else ''} on {device}"
          f"{' (' + torch.cuda.get_device_name(device) + ')' if device.startswith('cuda') else ''}, torch "
          f"{torch.__version__}", flush=True)
    checks = Checks()
    with tempfile.TemporaryDirectory(prefix="rsd-gpu-check-") as tmp:
        root = Path(tmp)
        for method in methods:
            for precision in ("fp32", "bf16"):
                checks.run(f"train/{method}/{precision}",
                           lambda m=method, pr=precision: check_train(m, pr, root / f"{m}-{pr}", device))
        checks.run("train/metra/compiled",
                   lambda: check_train("metra", "fp32", root / "compiled", device, compile_mode="default"))
        checks.run("resume", lambda: check_resume(root / "resume", device))
        checks.run("seeds", lambda: check_seeds(root / "seeds", device))
        run = train(tiny("rsd", root / "served", device))
        checks.run("eval", lambda: cli("eval", str(run), "--no-goals", "--protocol", "authors", "--no-pictures"))
        checks.run("video", lambda: cli("video", str(run), "--skills", "1", "--steps", "2", "--size", "32"))
        checks.run("load", lambda: check_load(run, device))
        for method in methods:
            checks.run(f"agreement/{method}", lambda m=method: check_agreement(m, device))
        checks.run("step/fp32", lambda: ms_per_step(device, "fp32", args.tiny))
        if device.startswith("cuda"):
            checks.run("step/tf32", lambda: ms_per_step(device, "fp32", args.tiny, tf32=True))
        checks.run("step/bf16", lambda: ms_per_step(device, "bf16", args.tiny))
        checks.run("collect/threads", lambda: collect_threads(args.tiny))
        checks.run("h2d/minibatch", lambda: h2d_copies(device, args.tiny))
        checks.run("step/fp32/compiled", lambda: ms_per_step(device, "fp32", args.tiny, compile_mode="default"))
        if device.startswith("cuda"):  # CUDA graphs: the launch-bound step replayed as one graph
            checks.run("step/fp32/cuda-graphs",
                       lambda: ms_per_step(device, "fp32", args.tiny, compile_mode="reduce-overhead"))
    print(f"{checks.failed} failed" if checks.failed else "all checks passed")
    return checks.failed


if __name__ == "__main__":
    sys.exit(main())
