"""How many dimensions a run's representation uses over the maze: the effective rank of ψ (RSD) or φ (the others)
of pointmaze-large's free cells' centres at rest, from a run's checkpoints.

The metrics' ``repr_effective_rank`` is the same measure over the epoch's trajectories' final states, so it also
depends on where the trajectories end; this one holds the states fixed. Effective rank (Roy & Vetterli, as in
``rsd.training.diagnostics``): 1 when the representation maps the maze onto one line, up to the skill dimension.

    python benches/python/repr_rank.py RUN_DIR [RUN_DIR ...] --epochs 20 40
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

import rsd
from rsd.envs.maze import POINTMAZE_LARGE
from rsd.storage.checkpoint import CheckpointError
from rsd.storage.runlog import RunDirError
from rsd.training.diagnostics import representation_spread


def maze_rank(run: Path, epoch: int) -> float:
    """ψ's (φ's) effective rank over the free cells' centres, velocities 0, at checkpoint ``epoch`` of ``run``."""
    agent = rsd.load(run, epoch, device="cpu")
    if agent.config.env != "pointmaze-large":
        raise SystemExit(f"{run}: repr_rank reads pointmaze-large runs only, not {agent.config.env!r}")
    xy = POINTMAZE_LARGE.cell_centres(POINTMAZE_LARGE.free_cells)
    obs = torch.as_tensor(np.concatenate([xy, np.zeros_like(xy)], axis=1), dtype=torch.float32)
    z = agent.method.represent(obs).float().cpu().numpy()
    return representation_spread(z)["repr_effective_rank"]


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dirs", nargs="+", type=Path)
    p.add_argument("--epochs", nargs="+", type=int, required=True, help="checkpoint epochs to read")
    args = p.parse_args(argv)
    print("| run | " + " | ".join(f"rank over the maze, epoch {e}" for e in args.epochs) + " |")
    print("|---|" + "---|" * len(args.epochs))
    for run in args.run_dirs:
        try:
            ranks = [maze_rank(run, e) for e in args.epochs]
        except (CheckpointError, RunDirError, ValueError) as err:
            print(f"repr_rank: {err}", file=sys.stderr)
            return 2
        print(f"| {run.name} | " + " | ".join(f"{r:.2f}" for r in ranks) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
