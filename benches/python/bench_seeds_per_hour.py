"""Seed-epochs per hour: seeds trained together (`rsd sweep --vectorize N`) against `rsd sweep --jobs 2`.

    python benches/python/bench_seeds_per_hour.py                                  # pointmaze-large, RSD and METRA
    python benches/python/bench_seeds_per_hour.py --env antmaze-large --ns 1,4,8
    python benches/python/bench_seeds_per_hour.py --quick                          # a smoke test (seconds)

Every layout is P processes started at once, each with T torch threads, each training N seeds of the cpu
preset with `rsd.training.vectorised.train_seeds` (N = 1 is a plain single run, `rsd.training.trainer.train`,
which is what `rsd sweep --jobs 2 --set torch_threads=1` runs). The baseline is 2 × 1 thread × 1 seed. Each
process trains until its replay buffers are ready (min_buffer_size), one more epoch as a warm-up, then
``--epochs`` timed epochs; it writes its run folders to a temporary folder, which is removed afterwards.

Columns: ms per seed per gradient step = (sample + representation + SAC time) per seed / G from the runs'
metrics; seed-epochs per hour = the sum over the P processes of (N × timed epochs / the process's time for
them), the processes running side by side; × baseline = that over the baseline's; peak RSS per seed = the
process's peak resident memory / N. A full replay buffer's size (buffer_size transitions) is printed once:
the buffers are allocated at that size but only the pages written count in the RSS. The timed window holds
no RSD stage boundary after the first ones and no evaluation: it measures the epochs that make up most of
a run.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import resource
import shutil
import sys
import tempfile
from pathlib import Path

import polars as pl

QUICK = dict(trajectories_per_epoch=4, max_path_length=50, min_buffer_size=200, buffer_size=5_000, batch_size=32,
             hidden_dim=32, grad_steps_per_epoch=4, population_size=3, gen_steps=5, stage_repeat=1)


def _config(env: str, method: str, epochs: int, out: str, threads: int, quick: bool):
    from rsd.config import make_config, resolve

    cfg = resolve(make_config("cpu", method, env, out=out, torch_threads=threads, eval_every=0,
                              **(QUICK if quick else {})))
    per_epoch = cfg.trajectories_per_epoch * cfg.max_path_length
    fill = -(-cfg.min_buffer_size // per_epoch)  # epochs until the buffer is ready (the first updating one)
    warm = fill  # index of the warm-up epoch: the first with gradient steps
    total = warm + 1 + epochs
    return dataclasses.replace(cfg, total_env_steps=total * per_epoch, checkpoint_every=total), warm + 1, total


def _worker(conn, env: str, method: str, seeds: list[int], epochs: int, threads: int, out: str, quick: bool) -> None:
    from rsd.training.trainer import train
    from rsd.training.vectorised import train_seeds

    cfg, first, total = _config(env, method, epochs, out, threads, quick)
    cfgs = [dataclasses.replace(cfg, seed=s) for s in seeds]
    quiet = open("/dev/null", "w")
    sys.stderr = quiet  # the progress bars
    if len(cfgs) == 1:
        runs = [train(cfgs[0])]
    else:
        runs = train_seeds(cfgs, report=lambda line: None)
    seconds = update = 0.0
    for run in runs:
        # The last epoch also writes the final checkpoint: it is left out of the timed window.
        frame = pl.read_parquet(run / "metrics.parquet").filter((pl.col("epoch") >= first) & (pl.col("epoch") < total - 1))
        seconds += float(frame["time_epoch"].sum())
        update += float((frame["time_sample"] + frame["time_representation"] + frame["time_sac"]).sum())
    timed = total - 1 - first
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    conn.send({"seeds": len(seeds), "epochs": timed, "seconds": seconds, "update": update,
               "grad_steps": timed * cfg.grad_steps_per_epoch, "rss": rss})
    conn.close()


def _buffer_bytes(env: str, quick: bool) -> int:
    from rsd._core import TransitionBuffer
    from rsd.config import make_config, resolve
    from rsd.envs import make_env

    cfg = resolve(make_config("cpu", "rsd", env, **(QUICK if quick else {})))
    probe_env = make_env(env, seed=0)
    obs_dim = probe_env.observation_space.shape[0]
    action_dim = probe_env.action_space.shape[0]
    probe_env.close()
    return int(TransitionBuffer(cfg.buffer_size, obs_dim, action_dim, cfg.skill_dim).nbytes)


def measure(env: str, method: str, procs: int, threads: int, n: int, epochs: int, quick: bool) -> dict:
    """One layout: ``procs`` processes × ``n`` seeds, started together; their summed rate."""
    ctx = multiprocessing.get_context("spawn")
    root = tempfile.mkdtemp(prefix="bench-seeds-")
    try:
        jobs = []
        for p in range(procs):
            receiver, sender = ctx.Pipe(duplex=False)
            seeds = list(range(p * n, (p + 1) * n))
            proc = ctx.Process(target=_worker, args=(sender, env, method, seeds, epochs, threads,
                                                     str(Path(root) / f"p{p}"), quick))
            proc.start()
            sender.close()
            jobs.append((proc, receiver))
        results = []
        for proc, receiver in jobs:
            results.append(receiver.recv())
            proc.join()
    finally:
        shutil.rmtree(root, ignore_errors=True)
    rate = sum(r["seeds"] * r["epochs"] / r["seconds"] for r in results) * 3600
    ms = 1000 * sum(r["update"] for r in results) / sum(r["seeds"] * r["grad_steps"] for r in results)
    rss = max(r["rss"] / r["seeds"] for r in results)
    return {"rate": rate, "ms": ms, "rss": rss}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="pointmaze-large")
    p.add_argument("--methods", default="rsd,metra")
    p.add_argument("--ns", default="1,2,4,8,16", help="seeds per process (default 1,2,4,8,16)")
    p.add_argument("--layouts", default="2x1,1x2", help="processes x threads (default 2x1,1x2)")
    p.add_argument("--epochs", type=int, default=4, help="timed epochs per process (default 4)")
    p.add_argument("--quick", action="store_true", help="tiny runs, N = 1, 2, layout 2x1: a smoke test")
    a = p.parse_args()
    if a.quick:
        a.ns, a.layouts, a.epochs = "1,2", "2x1", 2
    ns = [int(v) for v in a.ns.split(",")]
    layouts = [tuple(int(v) for v in lay.split("x")) for lay in a.layouts.split(",")]
    full = _buffer_bytes(a.env, a.quick)
    print(f"{a.env}, cpu preset{' (quick: tiny sizes)' if a.quick else ''}; {a.epochs} timed epochs per process; "
          f"a full replay buffer is {full / 2**20:,.0f} MiB per seed ({8 * full / 2**30:.1f} GiB for 8 seeds)\n")
    for method in a.methods.split(","):
        base = measure(a.env, method, 2, 1, 1, a.epochs, a.quick)
        print(f"{method}: baseline (2 processes × 1 thread, one seed each, as `rsd sweep --jobs 2 --set "
              f"torch_threads=1`): {base['ms']:.2f} ms per seed per gradient step, {base['rate']:.0f} seed-epochs "
              f"per hour\n")
        print("| method | processes × threads | N per process | ms per seed per gradient step | seed-epochs per hour "
              "| × baseline | peak RSS per seed (MiB) |")
        print("|---|---|---|---|---|---|---|")
        for procs, threads in layouts:
            for n in ns:
                r = base if (procs, threads, n) == (2, 1, 1) else measure(a.env, method, procs, threads, n, a.epochs,
                                                                           a.quick)
                print(f"| {method} | {procs} × {threads} | {n} | {r['ms']:.2f} | {r['rate']:.0f} | "
                      f"{r['rate'] / base['rate']:.2f} | {r['rss'] / 2**20:.0f} |", flush=True)
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
