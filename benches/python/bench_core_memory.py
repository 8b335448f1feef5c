"""Peak memory of a 3M-capacity TransitionBuffer (obs 29): filling, sampling, save and load.

Each phase runs in a fresh subprocess and reports its peak RSS (ru_maxrss), so one phase's
high-water mark does not hide another's.

    python benches/python/bench_core_memory.py [--capacity 3000000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, resource, sys, time
import numpy as np
from rsd._core import TransitionBuffer
phase, capacity, path = sys.argv[1], int(sys.argv[2]), sys.argv[3]
def rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
base = rss_mb()
t0 = time.perf_counter()
if phase == "fill":
    buf = TransitionBuffer(capacity, 29, 8, 4, seed=0)
    rng = np.random.default_rng(0)
    obs = rng.standard_normal((16, 300, 29), dtype=np.float32)
    act = rng.standard_normal((16, 300, 8), dtype=np.float32)
    sk = rng.standard_normal((16, 4), dtype=np.float32)
    dn = np.zeros((16, 300), np.float32)
    for _ in range(capacity // 4800 + 1):
        buf.add_paths(obs, obs, act, sk, dn)
    for _ in range(100):
        buf.sample(1024)
    filled = rss_mb()
    t1 = time.perf_counter()
    buf.save(path)
    out = {"nbytes_mb": buf.nbytes / 2**20, "base_mb": base, "after_fill_mb": filled,
           "peak_after_save_mb": rss_mb(), "fill_s": t1 - t0, "save_s": time.perf_counter() - t1}
else:
    buf = TransitionBuffer.load(path)
    out = {"base_mb": base, "peak_after_load_mb": rss_mb(), "load_s": time.perf_counter() - t0, "len": len(buf)}
print(json.dumps(out))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--capacity", type=int, default=3_000_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "buffer.rsdbuf")
        fill = json.loads(subprocess.check_output([sys.executable, "-c", CHILD, "fill", str(args.capacity), path]))
        size_mb = os.path.getsize(path) / 2**20
        load = json.loads(subprocess.check_output([sys.executable, "-c", CHILD, "load", str(args.capacity), path]))
    all_columns_mb = args.capacity * (3 * 29 + 8 + 4 + 1) * 4 / 2**20
    print(f"capacity {args.capacity:,}, obs 29, action 8, skill 4")
    print(f"  buffer arrays:            {fill['nbytes_mb']:8.0f} MiB  (every column per transition would be {all_columns_mb:.0f} MiB)")
    print(f"  interpreter baseline:     {fill['base_mb']:8.0f} MiB")
    print(f"  peak RSS after fill:      {fill['after_fill_mb']:8.0f} MiB  (fill {fill['fill_s']:.1f} s)")
    print(f"  peak RSS after save:      {fill['peak_after_save_mb']:8.0f} MiB  (save {fill['save_s']:.1f} s, file {size_mb:.0f} MiB)")
    print(f"  peak RSS of a fresh load: {load['peak_after_load_mb']:8.0f} MiB  (load {load['load_s']:.1f} s)")
    peak = max(fill["peak_after_save_mb"], load["peak_after_load_mb"]) - fill["base_mb"]
    print(f"  worst peak over baseline / buffer size: {peak / fill['nbytes_mb']:.2f}×")


if __name__ == "__main__":
    main()
