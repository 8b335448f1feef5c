"""RSD's representation step under bf16: φ in fp32 vs plain bf16 vs the paired bf16 forward.

    python benches/python/bench_paired_phi.py [--widths 256,1024] [--threads N] [--repeats 7]

For each φ width (batch = width, as in the cpu and paper presets) it times one RSD representation step —
the φ/λ update on s, s′ and s0 plus the reward recompute on s, s′ (`RSD.update_representation` +
`RSD.rewards`, everything RSD does per gradient step besides SAC) — with precision bf16 and φ

* `fp32`:   φ in fp32 (`bf16_paired_phi=false`, the default before the paired forward existed),
* `plain`:  φ in plain bf16 autocast (`bf16_paired_phi=false bf16_representation=true`),
* `paired`: φ in bf16 with φ(s′) carried as φ(s) plus a layer-by-layer difference (the default),

and reports how accurate φ(s′) − φ(s) is in each mode: the median relative error against an fp64 copy of
the same network, on states 0.02 apart around |s| ≈ 5, with the weights scaled ×3 so |φ| is large (tens),
as in a trained φ. Ratios are fp32 ÷ mode (higher is faster).
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import torch
from _timing import median_us

from rsd.batch import Batch
from rsd.config import make_config, resolve
from rsd.methods import make_method
from rsd.nets import Encoder

OBS_DIM, ACTION_DIM, SKILL_DIM = 29, 8, 4
MODES = {
    "fp32": {"bf16_paired_phi": False},
    "plain": {"bf16_paired_phi": False, "bf16_representation": True},
    "paired": {},
}


def batch(rows: int, seed: int = 0) -> Batch:
    rng = np.random.default_rng(seed)
    obs = 5.0 * rng.standard_normal((rows, OBS_DIM))
    data = dict(obs=obs, next_obs=obs + 0.02 * rng.standard_normal((rows, OBS_DIM)),
                actions=rng.uniform(-1, 1, (rows, ACTION_DIM)), skills=rng.uniform(-1, 1, (rows, SKILL_DIM)),
                s0=rng.standard_normal((rows, OBS_DIM)), dones=np.zeros(rows))
    return Batch.from_numpy(data, "cpu")


def step_ms(width: int, mode: str, repeats: int) -> float:
    cfg = resolve(make_config("paper", "rsd", "antmaze-large", precision="bf16", hidden_dim=width,
                              batch_size=width, **MODES[mode]))
    torch.manual_seed(0)
    method = make_method("rsd", cfg, OBS_DIM, ACTION_DIM, SKILL_DIM, "cpu")
    b = batch(width)

    def one() -> None:
        method.update_representation(b)
        method.rewards(b)

    for _ in range(3):
        one()
    return median_us(one, repeats, min_batch_s=0.3) / 1e3


def step_error(width: int, mode: str) -> float:
    torch.manual_seed(0)
    enc = Encoder(OBS_DIM, SKILL_DIM, width, 2)
    with torch.no_grad():
        for p in enc.mean_net.parameters():
            p.mul_(3.0)
        ref = Encoder(OBS_DIM, SKILL_DIM, width, 2).double()
        ref.load_state_dict(enc.state_dict())
        b = batch(1024, seed=1)
        truth = ref.mean(b.next_obs.double()) - ref.mean(b.obs.double())
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=mode != "fp32"):
            a, c = enc.mean_pair(b.obs, b.next_obs, paired=mode == "paired")
        err = ((c - a).double() - truth).norm(dim=-1) / truth.norm(dim=-1)
        return float(err.median())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--widths", default="256,1024")
    ap.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    widths = [int(w) for w in args.widths.split(",")]
    print(f"torch {torch.__version__}, {args.threads} threads; RSD representation step (φ/λ update on 3B rows + "
          "reward recompute on 2B rows), precision bf16, batch = width; median of "
          f"{args.repeats} repeats\n")
    print("| width | φ mode | ms / step | fp32 ÷ mode | median error of φ(s′)−φ(s) vs fp64 |")
    print("|---|---|---|---|---|")
    for width in widths:
        base = None
        for mode in MODES:
            ms = step_ms(width, mode, args.repeats)
            base = base or ms
            print(f"| {width} | {mode} | {ms:.2f} | {base / ms:.2f}× | {100 * step_error(width, mode):.3g} % |",
                  flush=True)


if __name__ == "__main__":
    main()
