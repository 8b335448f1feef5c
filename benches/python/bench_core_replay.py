"""TransitionBuffer from Python vs numpy and torch replay layouts, in the same run.

    python benches/python/bench_core_replay.py
"""

from __future__ import annotations

import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(__file__))
from _timing import median_us, print_table, row  # noqa: E402

from rsd._core import TransitionBuffer  # noqa: E402

OBS, ACT, SKILL, T, B = 29, 8, 4, 300, 16


def filled_buffer(capacity: int, rng: np.random.Generator) -> TransitionBuffer:
    buf = TransitionBuffer(capacity, OBS, ACT, SKILL, seed=0)
    obs = rng.standard_normal((B, T, OBS), dtype=np.float32)
    act = rng.standard_normal((B, T, ACT), dtype=np.float32)
    skills = rng.standard_normal((B, SKILL), dtype=np.float32)
    dones = np.zeros((B, T), np.float32)
    for _ in range(capacity // (B * T) + 1):
        buf.add_paths(obs, obs, act, skills, dones)
    return buf


def run(capacity: int = 1_000_000, batch: int = 1024) -> list[dict]:
    rng = np.random.default_rng(0)
    buf = filled_buffer(capacity, rng)
    ours = median_us(lambda: buf.sample(batch))

    # numpy: one array per column, fancy indexing (SB3's layout).
    cols = {k: rng.standard_normal((capacity, w), dtype=np.float32)
            for k, w in [("obs", OBS), ("next_obs", OBS), ("actions", ACT), ("skills", SKILL), ("s0", OBS), ("dones", 1)]}

    def numpy_fancy():
        idx = rng.integers(0, capacity, batch)
        return {k: v[idx] for k, v in cols.items()}

    # numpy np.take(out=) into preallocated outputs.
    outs = {k: np.empty((batch, v.shape[1]), np.float32) for k, v in cols.items()}

    def numpy_take():
        idx = rng.integers(0, capacity, batch)
        for k, v in cols.items():
            np.take(v, idx, axis=0, out=outs[k])
        return outs

    # torch: one packed row array + index_select (the best pure-Python layout measured).
    packed = torch.from_numpy(np.concatenate(list(cols.values()), axis=1))

    def torch_packed():
        idx = torch.randint(0, capacity, (batch,))
        return torch.index_select(packed, 0, idx)

    rows = [row(f"sample({batch}) @ {capacity:,}, obs {OBS}", ours, median_us(numpy_fancy), "numpy fancy indexing")]
    rows.append(row(f"sample({batch}) @ {capacity:,}, obs {OBS}", ours, median_us(numpy_take), "numpy take(out=), preallocated"))
    threads = torch.get_num_threads()
    rows.append(row(f"sample({batch}) @ {capacity:,}, obs {OBS}", ours, median_us(torch_packed),
                    f"torch packed index_select ({threads} thr)"))
    torch.set_num_threads(1)
    rows.append(row(f"sample({batch}) @ {capacity:,}, obs {OBS}", ours, median_us(torch_packed),
                    "torch packed index_select (1 thr)"))
    torch.set_num_threads(threads)

    path = [rng.standard_normal((T, OBS), dtype=np.float32)] * 2 + [
        rng.standard_normal((T, ACT), dtype=np.float32), rng.standard_normal(SKILL).astype(np.float32), np.zeros(T, np.float32)]

    def numpy_add():
        start = rng.integers(0, capacity - T)
        for k, v in zip(["obs", "next_obs", "actions"], path[:3]):
            cols[k][start:start + T] = v
        cols["skills"][start:start + T] = path[3]
        cols["s0"][start:start + T] = path[0][0]
        cols["dones"][start:start + T, 0] = path[4]

    rows.append(row(f"add_path(T={T}) @ {capacity:,}", median_us(lambda: buf.add_path(*path)), median_us(numpy_add),
                    "numpy slice assignment"))
    return rows


if __name__ == "__main__":
    print_table(run())
