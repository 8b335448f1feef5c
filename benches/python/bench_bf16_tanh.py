"""bf16 tanh on the CPU: torch's bf16 kernel vs fp32 tanh rounded to bf16 (rsd.nets.policy_tanh), same bits.

    python benches/python/bench_bf16_tanh.py [--sizes 256,1024] [--repeats 15]

Times forward and backward for square [n, n] bf16 tensors (the policy trunk's activation at the cpu and paper
sizes) and prints ms per call and the ratio torch ÷ ours.
"""

from __future__ import annotations

import argparse

import torch
from _timing import median_us

from rsd.nets import policy_tanh


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="256,1024")
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads\n")
    print("| size | pass | torch.tanh (bf16) ms | policy_tanh ms | torch ÷ ours |")
    print("|---|---|---|---|---|")
    for n in (int(s) for s in args.sizes.split(",")):
        x = torch.randn(n, n).bfloat16()
        upstream = torch.randn(n, n).bfloat16()
        for name, make in (("forward", lambda fn: (lambda: fn(x))),
                           ("forward + backward", lambda fn: (lambda: fn(x.requires_grad_(True)).backward(upstream)))):
            ref = median_us(make(torch.tanh), args.repeats) / 1e3
            ours = median_us(make(policy_tanh), args.repeats) / 1e3
            x.requires_grad_(False)
            x.grad = None
            print(f"| {n} | {name} | {ref:.3f} | {ours:.3f} | {ref / ours:.2f}× |", flush=True)


if __name__ == "__main__":
    main()
