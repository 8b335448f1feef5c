"""`rsd eval RUN_DIR`: evaluate a run's checkpoint the way the paper does (rsd.evaluation.run).

CoverCoords under the `authors` and/or `metra` protocol (docs/reference.md §8.1), zero-shot goal reaching on the mazes
(FD / AR, docs/reference.md §8.2), rows appended to RUN_DIR/eval.parquet (re-evaluating replaces the same evaluation's
rows), pictures in RUN_DIR/pictures/, one summary line per checkpoint on stdout.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from rsd.cli._parsers import add_command
from rsd.storage.results import COVER_PROTOCOLS, SUCCESS_RULES

EXAMPLES = """\
examples:
  rsd eval runs/pointmaze-large__rsd__0__20261213-101500                  # newest checkpoint, both protocols
  rsd eval RUN --checkpoint 120 --protocol authors --success-rule final-distance
  rsd eval RUN --checkpoint all --no-pictures                             # every kept checkpoint

Zero-shot variants per method: rsd → rsd; metra → metra-d, metra-f; lsd → lsd-d, lsd-f; diayn; dads
(see docs/evaluation.md). Thresholds: 0.25 (pointmaze, maze2d units), 1.0 (ant mazes).
"""


def add_parser(sub: Any) -> None:
    p = add_command(sub, "eval", help="evaluate a run's checkpoint: CoverCoords, zero-shot goals, pictures",
                    description=__doc__, epilog=EXAMPLES)
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run folder written by rsd train")
    p.add_argument("--checkpoint", default=None, metavar="N|all",
                   help="checkpoint epoch to evaluate, or 'all' (default: the newest valid one)")
    p.add_argument("--protocol", default="all", choices=[*COVER_PROTOCOLS, "all"],
                   help="CoverCoords protocol: authors (100 U[-1,1]^d skills, stochastic), metra (48 prior "
                        "skills, deterministic) or all (default)")
    p.add_argument("--no-goals", action="store_true", help="skip zero-shot goal reaching")
    p.add_argument("--success-rule", default="early-stop", choices=SUCCESS_RULES,
                   help="zero-shot success: early-stop (default, authors' iod code) or final-distance")
    p.add_argument("--deterministic-goals", action="store_true",
                   help="zero-shot with the policy's mean action (default: stochastic, as the authors)")
    p.add_argument("--trajectories", type=int, default=None, metavar="N",
                   help="override the protocols' trajectory count (100 / 48); for quick looks only")
    p.add_argument("--no-pictures", action="store_true", help="do not draw pictures")
    p.add_argument("--device", default=None, help="torch device (default: the run's)")


def _checkpoints(run_dir: str, spec: str | None) -> list[int | None]:
    from rsd.storage.checkpoint import (
        CheckpointError,
        checkpoint_epoch,
        list_checkpoints,
    )

    if spec is None:
        return [None]
    if spec == "all":
        found = [checkpoint_epoch(p) for p in list_checkpoints(run_dir)]
        if not found:
            raise CheckpointError(f"{run_dir}: no checkpoints")
        return list(found)
    try:
        epoch = int(spec)
    except ValueError:
        raise CheckpointError(f"--checkpoint must be an epoch number or 'all', got {spec!r}") from None
    if epoch < 0:
        raise CheckpointError(f"--checkpoint must be >= 0, got {epoch}")
    return [epoch]


def run(args: argparse.Namespace) -> int:
    from rsd.config import ConfigError, validate_device
    from rsd.storage.checkpoint import CheckpointError
    from rsd.storage.runlog import RunDir, RunDirError

    try:
        if args.trajectories is not None and args.trajectories < 1:
            raise ConfigError(f"--trajectories must be >= 1, got {args.trajectories}")
        if args.device is not None:
            validate_device(args.device)
        run_dir = RunDir.open(args.run_dir)
        epochs = _checkpoints(args.run_dir, args.checkpoint)
        with run_dir.lock("rsd eval"):  # eval.parquet and the pictures are written into the run folder
            return _evaluate(args, epochs)
    except (CheckpointError, ConfigError, RunDirError) as e:
        print(f"rsd: error: {e}", file=sys.stderr)
        return 2


def evaluate_run(run_dir: str, request: Any, *, epoch: int | None = None, device: str | None = None,
                 pictures: bool = True) -> Any:
    """Evaluate one checkpoint of a run (``rsd.load``: its networks, not its replay buffer), store the rows in
    its folder and (optionally) draw the pictures; the ``EvalOutcome``."""
    from rsd.agent import load
    from rsd.evaluation.run import evaluate_agent, store

    agent = load(run_dir, "latest" if epoch is None else epoch, device)
    outcome = evaluate_agent(agent.config, agent.method, agent.sac, request, epoch=agent.epoch,
                             env_steps=agent.env_steps, generator=agent.generator)
    store(agent.run_dir, agent.config, outcome)
    if pictures:
        from rsd.viz.pictures import draw_evaluation

        draw_evaluation(agent.run_dir, agent.config, agent.method, outcome)
    return outcome


def _evaluate(args: argparse.Namespace, epochs: list[int | None]) -> int:
    from rsd.evaluation.run import EvalRequest
    from rsd.storage.checkpoint import CheckpointError
    from rsd.storage.runlog import RunDirError

    request = EvalRequest(
        protocols=list(COVER_PROTOCOLS) if args.protocol == "all" else [args.protocol],
        zero_shot=not args.no_goals,
        success_rule=args.success_rule,
        goal_deterministic=args.deterministic_goals,
        num_trajectories=args.trajectories,
    )
    failed = 0
    for epoch in epochs:
        try:
            outcome = evaluate_run(args.run_dir, request, epoch=epoch, device=args.device,
                                   pictures=not args.no_pictures)
        except (CheckpointError, RunDirError) as e:
            print(f"rsd: error: {e}", file=sys.stderr)
            if len(epochs) == 1:
                return 2
            failed += 1
            continue
        print(outcome.summary(), flush=True)
    print(f"results: {args.run_dir.rstrip('/')}/eval.parquet")
    return 1 if failed else 0
