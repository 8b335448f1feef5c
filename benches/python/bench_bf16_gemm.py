"""fp32 vs bf16 matrix products of the shapes one training step runs, on this CPU.

    python benches/python/bench_bf16_gemm.py [--widths 256,1024] [--ks 4,8,32,64] [--repeats 15]

For a network of width W trained on minibatches of W rows (the cpu preset: 256, the paper: 1024) it times,
in fp32 and in bf16 (operands already bf16: what autocast's products cost, without its casts):

* ``hidden W→W``: the square hidden-layer product, forward ``addmm`` and the two backward products
  (weight gradient ``gᵀ·x``, input gradient ``g·W``);
* ``first K→W``: a first layer with K inputs (K = obs + skill [+ action] dims: 4–8 on the point maze,
  29–41 on the ant maze), the same three products;
* ``head W→K``: an output layer with K outputs (policy head 2A, φ's d, Q's 1).

It prints µs per product and the ratio bf16 ÷ fp32 (below 1: bf16 is faster). This is why
``--precision bf16`` pays at the paper's width and not at the cpu preset's (docs/precision.md): there
the square products are 2× faster in bf16 but the thin ones — which every network has at both ends — are
slower than in fp32.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import torch
from _timing import median_us


def products(rows: int, k_in: int, k_out: int, dtype: torch.dtype) -> dict[str, Callable[[], object]]:
    """Forward, weight-gradient and input-gradient products of a ``k_in → k_out`` linear layer on ``rows``."""
    x = torch.randn(rows, k_in, dtype=dtype)
    w = torch.randn(k_out, k_in, dtype=dtype)
    b = torch.randn(k_out, dtype=dtype)
    g = torch.randn(rows, k_out, dtype=dtype)
    return {"forward": lambda: torch.addmm(b, x, w.t()), "dW": lambda: g.t() @ x, "dx": lambda: g @ w}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--widths", default="256,1024", help="network widths W (rows = W)")
    ap.add_argument("--ks", default="4,8,32,64", help="thin dimensions K of first layers and heads")
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args(argv)
    try:
        widths = [int(v) for v in args.widths.split(",")]
        ks = [int(v) for v in args.ks.split(",")]
    except ValueError:
        raise SystemExit("--widths and --ks take comma-separated positive integers") from None
    if min(widths + ks) < 1 or args.repeats < 1:
        raise SystemExit("--widths, --ks and --repeats must be positive")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads; rows = width; µs per product\n")
    print("| width | layer | product | fp32 µs | bf16 µs | bf16 ÷ fp32 |")
    print("|---|---|---|---|---|---|")
    for width in widths:
        layers = [("hidden", width, width)]
        layers += [(f"first {k}→{width}", k, width) for k in ks]
        layers += [(f"head {width}→{k}", width, k) for k in ks]
        for name, k_in, k_out in layers:
            fp32 = products(width, k_in, k_out, torch.float32)
            bf16 = products(width, k_in, k_out, torch.bfloat16)
            label = f"hidden {width}→{width}" if name == "hidden" else name
            for product in fp32:
                a = median_us(fp32[product], args.repeats)
                b = median_us(bf16[product], args.repeats)
                print(f"| {width} | {label} | {product} | {a:.1f} | {b:.1f} | {b / a:.2f} |", flush=True)


if __name__ == "__main__":
    main()
