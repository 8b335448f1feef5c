"""Collection speed: 16 envs × 300 steps with a 2×256 tanh-Gaussian MLP policy.

    python benches/python/bench_collect.py                     # pointmaze-large and antmaze-large
    python benches/python/bench_collect.py --env ant --repeats 7

For every env it times, in the same run and interleaved (so machine noise hits all alike):

* ``batch×N``: :class:`rsd.envs.collect.Collector` with the ``batch`` backend on N MuJoCo threads;
* ``loop``: the same collector stepping each env's ``MjData`` with ``mj_step`` from Python;
* ``split``: half the envs stepped here, half in one subprocess worker (the split that measured
  best for Gymnasium's ant maze), each half with a one-thread ``batch``; an experiment, not a backend;
* ``sync``: ``gymnasium.vector.SyncVectorEnv`` over the same envs, stepped with the same policy —
  the baseline every ratio is against.

CPU time is this process's (all its threads; the split worker's is not counted): with free cores, wall
time ≈ CPU time / threads; when the wall time is well above that, other work held the cores.

Targets: ≤ 0.4 s per collection on pointmaze-large, ≤ 1.8 s on antmaze-large. Medians of
``--repeats`` runs are printed; the machine is shared, so compare ratios within one run.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time
from collections.abc import Callable
from functools import partial
from multiprocessing.connection import Connection
from typing import Any

import gymnasium
import numpy as np
import torch
from torch import nn

from rsd.envs import make_env
from rsd.envs.collect import Collector, _BatchStepper

NUM_ENVS = 16
STEPS = 300
SKILL_DIM = 4


class TanhGaussianMLP(nn.Module):
    """A 2×256 MLP policy: (obs, skill) → tanh(N(mean, std)) or tanh(mean)."""

    def __init__(self, obs_dim: int, skill_dim: int, action_dim: int, width: int = 256) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_dim + skill_dim, width), nn.ReLU(),
            nn.Linear(width, width), nn.ReLU(),
            nn.Linear(width, 2 * action_dim),
        )

    def forward(self, obs: torch.Tensor, skills: torch.Tensor, deterministic: bool) -> torch.Tensor:
        mean, log_std = self.net(torch.cat([obs, skills], dim=-1)).chunk(2, dim=-1)
        if deterministic:
            return torch.tanh(mean)
        std = log_std.clamp(-5.0, 2.0).exp()
        return torch.tanh(mean + std * torch.randn_like(mean))


def _worker(conn: Connection, env_name: str, seeds: list[int]) -> None:
    envs = [make_env(env_name, seed=s, max_episode_steps=STEPS) for s in seeds]
    stepper = _BatchStepper(envs, envs[0].unwrapped, threads=1)  # type: ignore[arg-type]
    while True:
        message = conn.recv()
        if message is None:
            break
        conn.send(stepper.start() if isinstance(message, str) else stepper.step(message))
    conn.close()


class SplitStepper:
    """Half of the envs stepped in this process, the other half in one worker process, concurrently."""

    def __init__(self, env_name: str, seeds: list[int], local: Collector) -> None:
        self.half = len(seeds) // 2
        self.local = _BatchStepper(local.envs[: self.half], local.kernel, threads=1)
        parent, child = mp.get_context("spawn").Pipe()
        self.process = mp.get_context("spawn").Process(target=_worker, args=(child, env_name, seeds[self.half:]),
                                                       daemon=True)
        self.process.start()
        self.conn = parent

    def _join(self, mine: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        theirs = self.conn.recv()
        return np.concatenate([mine[0], theirs[0]]), np.concatenate([mine[1], theirs[1]])

    def start(self) -> tuple[np.ndarray, np.ndarray]:
        self.conn.send("start")
        return self._join(self.local.start())

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.conn.send(np.ascontiguousarray(actions[self.half:]))
        return self._join(self.local.step(actions[: self.half]))

    def finish(self) -> None:
        self.local.finish()

    def close(self) -> None:
        self.conn.send(None)
        self.process.join(timeout=10)


def seeds_for(n: int) -> list[int]:
    return [int(s.generate_state(1, np.uint32)[0]) for s in np.random.SeedSequence(0).spawn(n)]


def sync_vector_collect(vec: gymnasium.vector.SyncVectorEnv, policy: TanhGaussianMLP, skills: torch.Tensor) -> None:
    obs, _ = vec.reset()
    with torch.inference_mode():
        for _ in range(STEPS):
            actions = policy(torch.from_numpy(obs), skills, False).numpy()
            obs, *_ = vec.step(actions)


def bench_env(env_name: str, repeats: int, thread_counts: list[int],
              with_split: bool) -> dict[str, tuple[float, float]]:
    seeds = seeds_for(NUM_ENVS)
    collectors: dict[str, Collector] = {}
    for n in thread_counts:
        collectors[f"batch×{n}"] = Collector.make(env_name, NUM_ENVS, backend="batch", threads=n,
                                                  policy_threads=None)
    collectors["loop"] = Collector.make(env_name, NUM_ENVS, backend="loop", policy_threads=None)
    if with_split:
        split = Collector.make(env_name, NUM_ENVS, backend="batch", threads=1, policy_threads=None)
        split._stepper = SplitStepper(env_name, seeds, split)
        collectors["split"] = split
    any_collector = next(iter(collectors.values()))
    policy = TanhGaussianMLP(any_collector.obs_dim, SKILL_DIM, any_collector.action_dim)
    skills = torch.rand(NUM_ENVS, SKILL_DIM) * 2 - 1
    vec = gymnasium.vector.SyncVectorEnv(
        [partial(make_env, env_name, seed=s, max_episode_steps=STEPS) for s in seeds])

    runs: dict[str, Callable[[], Any]] = {k: partial(c.collect, policy, skills) for k, c in collectors.items()}
    runs["sync"] = partial(sync_vector_collect, vec, policy, skills)
    wall: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    for k, run in runs.items():  # warm-up (first resets, lazy init)
        run()
    for _ in range(repeats):
        for k, run in runs.items():
            start, start_cpu = time.perf_counter(), time.process_time()
            run()
            wall[k].append(time.perf_counter() - start)
            cpu[k].append(time.process_time() - start_cpu)
    for c in collectors.values():
        c.close()
    vec.close()
    return {k: (statistics.median(wall[k]), statistics.median(cpu[k])) for k in runs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", action="append", help="env name (repeatable); default pointmaze-large, antmaze-large")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="batch thread counts to try")
    parser.add_argument("--no-split", action="store_true", help="skip the subprocess-split experiment")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch threads for the policy, in the collectors and the baseline alike")
    args = parser.parse_args()
    torch.set_num_threads(args.torch_threads)
    targets = {"pointmaze-large": 0.4, "antmaze-large": 1.8}
    print(f"{NUM_ENVS} envs × {STEPS} steps, 2×256 tanh-Gaussian MLP, torch threads {torch.get_num_threads()}, "
          f"median of {args.repeats}")
    for env_name in args.env or ["pointmaze-large", "antmaze-large"]:
        medians = bench_env(env_name, args.repeats, args.threads, not args.no_split)
        sync = medians["sync"][0]
        target = targets.get(env_name)
        print(f"{env_name}" + (f" (target ≤ {target} s)" if target else ""))
        for k, (w, c) in medians.items():
            print(f"  {k:>8}: {w:6.3f} s wall  {c:6.3f} s CPU (this process)   {sync / w:5.2f}× SyncVectorEnv")


if __name__ == "__main__":
    main()
