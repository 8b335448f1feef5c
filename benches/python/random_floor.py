"""The CoverCoords floor: uniform-random actions under the evaluation's protocol, and how far they carry the agent.

For each env and seed: 100 trajectories of the env's episode length (the authors' CoverCoords protocol's count)
with actions ~ U[-1, 1]^A, from fresh resets; prints CoverCoords (distinct unit floor cells visited after the
initial state) and the spread of the final x–y positions around the start (the largest distance and the
standard deviation of each coordinate). A trained skill policy that does not beat these numbers has not learned
to move its body.

    python benches/python/random_floor.py --env ant antmaze-medium --seeds 0-5
"""

from __future__ import annotations

import argparse

import numpy as np

from rsd.cli.smoke import UniformRandomPolicy
from rsd.evaluation.cover import cover_coords
from rsd.envs.collect import Collector


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", nargs="+", default=["ant", "antmaze-medium"])
    p.add_argument("--seeds", default="0-5", help="a range A-B or a comma list")
    p.add_argument("--trajectories", type=int, default=100)
    args = p.parse_args()
    if "-" in args.seeds:
        lo, hi = (int(x) for x in args.seeds.split("-"))
        seeds = list(range(lo, hi + 1))
    else:
        seeds = [int(x) for x in args.seeds.split(",")]
    print("env | seed | CoverCoords | max final distance from start | std of final x, y")
    for env in args.env:
        covers = []
        for seed in seeds:
            with Collector.make(env, 16, seed=seed) as collector:
                result = cover_coords(collector, UniformRandomPolicy(collector.action_dim, seed), 2,
                                      protocol="authors", seed=seed, num_trajectories=args.trajectories)
            xy = result.rollouts.xy
            final = xy[:, -1] - xy[:, 0]
            dist = np.linalg.norm(final, axis=1)
            covers.append(result.cover_coords)
            print(f"{env} | {seed} | {result.cover_coords} | {dist.max():.2f} | "
                  f"{final[:, 0].std():.2f}, {final[:, 1].std():.2f}")
        c = np.asarray(covers, float)
        print(f"{env} | mean ± std over {len(seeds)} seeds | {c.mean():.1f} ± {c.std(ddof=1) if len(c) > 1 else 0:.1f}")


if __name__ == "__main__":
    main()
