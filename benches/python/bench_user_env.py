"""Env steps/s of the generic collector (a registered env, stepped through Gymnasium) against the batched one.

    python benches/python/bench_user_env.py [--paths 3] [--envs 16]

Rows, all in one run: pointmaze-large through the batched MuJoCo backend (how the built-in env collects), the
same built-in env through its Gymnasium ``step`` (backend ``gym``), pointmaze registered as a user env (its
Gymnasium id ``rsd/PointMazeLarge-v0`` with ``coverage = info["xy"]``: the generic path), and Gymnasium's own
``HalfCheetah-v5`` registered as a user env (coverage: the torso's x). Each collects ``--paths`` rounds of
``--envs`` paths of 300 steps with uniform-random actions; the median round is reported.

The last rows step the same Gymnasium envs bare (no collector, no policy) in Gymnasium's ``SyncVectorEnv`` and
``AsyncVectorEnv`` (one subprocess per env): whether stepping the envs in parallel processes would pay here.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium
import numpy as np
import torch

from rsd.envs import make_env, register
from rsd.envs.collect import Collector

T = 300


def random_policy(action_dim: int):
    gen = torch.Generator().manual_seed(0)
    return lambda obs, skills, deterministic: torch.rand(obs.shape[0], action_dim, generator=gen) * 2 - 1


def measure(collector: Collector, paths: int) -> float:
    policy = random_policy(collector.action_dim)
    z = np.zeros((collector.num_envs, 2), np.float32)
    collector.collect(policy, z)  # warm-up
    times = []
    for _ in range(paths):
        t = time.perf_counter()
        collector.collect(policy, z)
        times.append(time.perf_counter() - t)
    return collector.num_envs * T / statistics.median(times)


def measure_vector(kind: str, gym_id: str, n: int, paths: int) -> float:
    """Env steps/s of ``n`` bare ``gym_id`` envs in Gymnasium's Sync- or AsyncVectorEnv, T steps per round."""
    cls = gymnasium.vector.AsyncVectorEnv if kind == "async" else gymnasium.vector.SyncVectorEnv
    envs = cls([lambda: gymnasium.make(gym_id, max_episode_steps=T + 1) for _ in range(n)])
    rng = np.random.default_rng(0)
    low, high = envs.single_action_space.low, envs.single_action_space.high
    actions = rng.uniform(low, high, (T, n, low.shape[0])).astype(np.float32)
    times = []
    try:
        for r in range(paths + 1):  # the first round is a warm-up
            envs.reset(seed=r)
            t = time.perf_counter()
            for a in actions:
                envs.step(a)
            times.append(time.perf_counter() - t)
    finally:
        envs.close()
    return n * T / statistics.median(times[1:])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--paths", type=int, default=3)
    p.add_argument("--envs", type=int, default=16)
    a = p.parse_args()
    register("pointmaze-generic", "rsd/PointMazeLarge-v0", coverage=lambda obs, info: info["xy"])
    register("halfcheetah", "HalfCheetah-v5", coverage=lambda obs, info: [info["x_position"]])
    rows = []
    for label, env, backend in (("pointmaze-large, batched MuJoCo", "pointmaze-large", "auto"),
                                ("pointmaze-large, Gymnasium step", "pointmaze-large", "gym"),
                                ("pointmaze registered (generic)", "pointmaze-generic", "auto"),
                                ("HalfCheetah-v5 registered (generic)", "halfcheetah", "auto")):
        envs = [make_env(env, seed=s, max_episode_steps=T) for s in range(a.envs)]
        with Collector(envs, max_episode_steps=T, backend=backend) as c:
            rows.append((label, c.backend, measure(c, a.paths)))
    for gym_id in ("rsd/PointMazeLarge-v0", "HalfCheetah-v5"):
        for kind in ("sync", "async"):
            rows.append((f"{gym_id}, bare, Gymnasium {kind.capitalize()}VectorEnv", kind,
                         measure_vector(kind, gym_id, a.envs, a.paths)))
    print(f"{a.envs} envs × {T} steps, uniform-random actions, median of {a.paths} rounds\n")
    print("| env | backend | env steps/s |")
    print("|---|---|---|")
    for label, backend, rate in rows:
        print(f"| {label} | {backend} | {rate:,.0f} |")


if __name__ == "__main__":
    main()
