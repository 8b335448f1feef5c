"""Timing helpers shared by the Python benchmark scripts."""

from __future__ import annotations

import time
from typing import Callable


def median_us(fn: Callable[[], object], repeats: int = 15, min_batch_s: float = 0.02) -> float:
    """Median wall time of one call of `fn` in microseconds.

    Each repeat times a batch of calls lasting at least `min_batch_s`, so short calls are not
    dominated by the timer; the median resists the noise of a shared machine.
    """
    fn()
    calls = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        if time.perf_counter() - t0 >= min_batch_s:
            break
        calls *= 2
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - t0) / calls)
    times.sort()
    return times[len(times) // 2] * 1e6


def row(op: str, ours_us: float, ref_us: float, ref: str) -> dict:
    return {"op": op, "ours_us": ours_us, "ref_us": ref_us, "ref": ref, "ratio": ref_us / ours_us}


def print_table(rows: list[dict]) -> None:
    print(f"{'operation':58s} {'ours µs':>10s} {'reference':>34s} {'ref µs':>10s} {'ref/ours':>9s}")
    for r in rows:
        print(f"{r['op']:58s} {r['ours_us']:10.1f} {r['ref']:>34s} {r['ref_us']:10.1f} {r['ratio']:8.1f}×")
