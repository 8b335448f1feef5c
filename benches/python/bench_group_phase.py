"""The gradient phase of one epoch of N seeds trained together: milliseconds per seed per gradient step.

Builds N seeds of one method (cpu preset unless --set says otherwise), collects one epoch each so that their
buffers are ready, runs one warm-up phase and then ``--phases`` timed ones of the shared gradient phase
(``SeedGroup.gradient_phase``: the stacked steps where the method is stacked, else seed after seed), and prints
one row per N with each phase's time and the smallest. To compare two versions of the code, run it from each
checkout in turn (alternated, on the same machine state) and compare the rows.

    python benches/python/bench_group_phase.py --method lsd --ns 2,4 [--steps 150] [--phases 3]
        [--env pointmaze-large] [--set skill_type=discrete ...] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time

import torch

from rsd.config import ConfigError, make_config, parse_override
from rsd.storage.runlog import RunDir
from rsd.training.timing import PartTimes
from rsd.training.trainer import EPOCH_PARTS, SeedGroup, open_trainer
from rsd.training.stacked import SeedStream
from rsd.training.vectorised import check_group

QUICK = dict(hidden_dim=32, batch_size=32, trajectories_per_epoch=4, max_path_length=50, min_buffer_size=200)


def phase_times(method: str, env: str, n: int, steps: int, phases: int, overrides: dict[str, object]) -> list[float]:
    """ms per seed per gradient step of each timed phase."""
    out = tempfile.mkdtemp(prefix="bench_group_phase-")
    base = make_config("cpu", method, env, out=out, torch_threads=1, grad_steps_per_epoch=steps, **overrides)
    # one epoch's collection readies the buffer, whatever the preset's threshold
    base = dataclasses.replace(base, min_buffer_size=base.trajectories_per_epoch * base.max_path_length)
    cfgs = check_group([dataclasses.replace(base, seed=s) for s in range(n)])
    trainers, streams = [], []
    for cfg in cfgs:
        with torch.random.fork_rng(devices=[]):
            trainer = open_trainer(cfg, RunDir.create(cfg), resume=False, restart=False)
            trainer.collect_epoch(PartTimes(EPOCH_PARTS))
            trainers.append(trainer)
            streams.append(SeedStream(trainer.device))
    group = SeedGroup(trainers, streams)
    members = tuple(range(n))
    times = []
    try:
        for k in range(phases + 1):
            t0 = time.perf_counter()
            group.gradient_phase(members, PartTimes(EPOCH_PARTS))
            if k:  # the first phase warms up
                times.append((time.perf_counter() - t0) / (n * steps) * 1e3)
    finally:
        for trainer in trainers:
            trainer.collector.close()
    if group.failed:
        raise RuntimeError(f"a seed diverged: {next(iter(group.failed.values()))}")
    return times


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--method", default="rsd")
    p.add_argument("--env", default="pointmaze-large")
    p.add_argument("--ns", default="2,4", help="seeds per group (default 2,4)")
    p.add_argument("--steps", type=int, default=150, help="gradient steps per phase (default 150)")
    p.add_argument("--phases", type=int, default=3, help="timed phases (default 3)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="config overrides")
    p.add_argument("--quick", action="store_true", help="tiny networks and batches: a smoke test")
    a = p.parse_args()
    torch.set_num_threads(1)
    try:
        ns = [int(x) for x in a.ns.split(",")]
        if any(n < 1 for n in ns) or a.steps < 1 or a.phases < 1:
            raise ValueError("--ns, --steps and --phases must be positive")
        overrides = {**(QUICK if a.quick else {}), **dict(parse_override(item) for item in a.set)}
        print(f"{a.method} on {a.env}: ms per seed per gradient step of the group's gradient phase, 1 thread")
        print("| N | each phase | smallest |")
        print("|---|---|---|")
        for n in ns:
            times = phase_times(a.method, a.env, n, a.steps, a.phases, overrides)
            print(f"| {n} | {' / '.join(f'{t:.2f}' for t in times)} | {min(times):.2f} |", flush=True)
    except (ConfigError, ValueError) as err:
        print(f"bench_group_phase: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
