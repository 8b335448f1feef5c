"""benches/python/bench_paired_phi.py at a tiny width: a row per φ mode, finite times, paired beats plain."""

import math

from _bench_scripts import run_bench, table_rows


def test_tiny_run_prints_a_row_per_mode_and_the_paired_error_is_smaller():
    proc = run_bench("bench_paired_phi.py", "--widths", "32", "--repeats", "1", "--threads", "1")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = table_rows(proc.stdout, "32")
    modes = {r[1]: r for r in rows}
    assert set(modes) == {"fp32", "plain", "paired"}
    for r in rows:
        assert math.isfinite(float(r[2])) and float(r[2]) > 0
    error = {m: float(r[4].rstrip(" %")) for m, r in modes.items()}
    assert error["fp32"] < 0.1 and error["paired"] < 10 < error["plain"], error
