"""Per-epoch wall time split (collect / sample / representation / SAC / generator / eval).

Runs a few real training epochs for each (size, precision) and prints the median split of the
epochs that update (the buffer is made ready after the first epoch so every later epoch does the
full 150 gradient steps).

    python benches/python/bench_epoch.py [--env pointmaze-large] [--method rsd] [--epochs 3]
                                         [--sizes cpu paper] [--precisions fp32 bf16]

`cpu` = the cpu preset (2×256 networks, minibatch 256); `paper` = the authors'/paper size
(2×1024, minibatch 1024). `bf16` keeps the representation nets in fp32 unless
`--bf16-representation` is given (the config field of that name; see docs/config.md).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile

import polars as pl

from rsd.config import make_config
from rsd.training.trainer import train

PARTS = ["time_collect", "time_sample", "time_representation", "time_sac", "time_generator", "time_eval"]


def measure(env: str, method: str, size: str, precision: str, epochs: int, bf16_repr: bool = False) -> dict[str, float]:
    preset = "cpu" if size == "cpu" else "authors"
    with tempfile.TemporaryDirectory() as out:
        cfg = make_config(preset, method, env, out=out, precision=precision, total_env_steps=(epochs + 1) * 4800,
                          min_buffer_size=4800, eval_every=epochs + 1, checkpoint_every=10**6,
                          bf16_representation=bf16_repr)
        df = pl.read_parquet(train(cfg) / "metrics.parquet")
    updating = df.filter(pl.col("grad_steps") > 0)
    label = precision + ("+repr" if bf16_repr and precision == "bf16" else "")
    row = {"size": size, "precision": label, "epochs": updating.height}
    for part in PARTS + ["time_epoch"]:
        values = [v for v in updating[part].to_list() if v is not None] if part in updating.columns else []
        row[part] = statistics.median(values) if values else 0.0
    row["grad_steps_per_s"] = cfg.grad_steps_per_epoch / max(row["time_sample"] + row["time_representation"]
                                                              + row["time_sac"], 1e-9)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default="pointmaze-large")
    ap.add_argument("--method", default="rsd")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--sizes", nargs="+", default=["cpu", "paper"], choices=["cpu", "paper"])
    ap.add_argument("--precisions", nargs="+", default=["fp32", "bf16"], choices=["fp32", "bf16"])
    ap.add_argument("--bf16-representation", action="store_true",
                    help="also run φ in bf16 (config bf16_representation; off by default)")
    args = ap.parse_args()
    rows = [measure(args.env, args.method, s, p, args.epochs, args.bf16_representation)
            for s in args.sizes for p in args.precisions]
    print(f"\n{args.method} on {args.env}, 16 × 300 env steps + 150 gradient steps per epoch (medians, seconds)")
    head = ["size", "precision", "epoch", "collect", "sample", "repr", "SAC", "generator", "eval", "grad/s"]
    print(" | ".join(f"{h:>9s}" for h in head))
    for r in rows:
        vals = [r["size"], r["precision"], r["time_epoch"], *[r[p] for p in PARTS], r["grad_steps_per_s"]]
        print(" | ".join(f"{v:>9.3f}" if isinstance(v, float) else f"{v:>9s}" for v in vals))


if __name__ == "__main__":
    main()
