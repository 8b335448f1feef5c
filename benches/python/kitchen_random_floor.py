"""The kitchen's floor: uniform-random actions under the periodic evaluation's task score, for each control.

For each control and seed: as many trajectories as the evaluation of a discrete d-24 run rolls out (24, one per
skill) of 50 steps with actions ~ U[-1, 1]^A, from the fixed start; prints which of METRA's six tasks some step
of some trajectory passed (the evaluation's score), and the mean distance the hand moved per step. A skill
policy has learned something about the kitchen only where it completes more tasks than this.

    python benches/python/kitchen_random_floor.py --seeds 0-15 [--controls end_effector,joint_velocity]
"""

from __future__ import annotations

import argparse
import math
import statistics

import mujoco
import numpy as np

from rsd.cli.smoke import UniformRandomPolicy
from rsd.envs.kitchen import HAND_BODY, METRA_TASKS, TASKS
from rsd.evaluation.kitchen import kitchen_tasks
from rsd.envs.collect import Collector

TRAJECTORIES = 24  # one per one-hot skill of the kitchen's d = 24
STEPS = 50


def seeds_of(text: str) -> list[int]:
    if "-" in text:
        lo, hi = (int(x) for x in text.split("-"))
        return list(range(lo, hi + 1))
    return [int(x) for x in text.split(",")]


def hand_move_per_step(control: str, seed: int) -> float:
    """Mean hand displacement per step (m) of one random 50-step episode."""
    from rsd.envs import make_env

    env = make_env("kitchen", seed=seed, max_episode_steps=STEPS, kitchen_control=control)
    raw = env.unwrapped
    hand = mujoco.mj_name2id(raw.model, mujoco.mjtObj.mjOBJ_BODY, HAND_BODY)
    env.reset()
    rng = np.random.default_rng(seed)
    moves = []
    for _ in range(STEPS):
        before = raw.data.xpos[hand].copy()
        env.step(rng.uniform(-1, 1, env.action_space.shape))
        moves.append(float(np.linalg.norm(raw.data.xpos[hand] - before)))
    env.close()
    return statistics.mean(moves)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="0-15", help="a range A-B or a comma list")
    p.add_argument("--controls", default="end_effector,joint_velocity")
    args = p.parse_args()
    seeds = seeds_of(args.seeds)
    six = [TASKS.index(t) for t in METRA_TASKS]
    print("control | seed | tasks (of METRA's 6) | which | hand move per step (cm)")
    for control in args.controls.split(","):
        scores, moves = [], []
        for seed in seeds:
            with Collector.make("kitchen", 8, seed=seed, max_episode_steps=STEPS, kitchen_control=control) as c:
                result = kitchen_tasks(c, UniformRandomPolicy(c.action_dim, seed), np.eye(TRAJECTORIES, dtype=np.float32))
            done = result.done[:, six].any(axis=0)
            scores.append(int(done.sum()))
            moves.append(hand_move_per_step(control, seed))
            names = ",".join(t for t, d in zip(METRA_TASKS, done, strict=True) if d) or "-"
            print(f"{control} | {seed} | {scores[-1]} | {names} | {100 * moves[-1]:.2f}", flush=True)
        n = len(scores)
        mean, sd = statistics.mean(scores), statistics.stdev(scores) if n > 1 else 0.0
        half = 1.96 * sd / math.sqrt(n) if n > 1 else float("nan")
        hit = sum(s > 0 for s in scores)
        print(f"{control}: {mean:.3f} ± {sd:.3f} tasks (95% CI ±{half:.3f}, {n} seeds; a task on {hit} of {n}); "
              f"hand {100 * statistics.mean(moves):.2f} cm per step")


if __name__ == "__main__":
    main()
