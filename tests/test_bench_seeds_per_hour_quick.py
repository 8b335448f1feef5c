"""benches/python/bench_seeds_per_hour.py runs its layouts and prints a row per N (a smoke check; the quick
numbers mean nothing)."""

from __future__ import annotations

from tests._bench_scripts import run_bench


def test_the_table_has_a_row_per_method_and_n():
    done = run_bench("bench_seeds_per_hour.py", "--quick", timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    for method in ("rsd", "metra"):
        rows = [line for line in done.stdout.splitlines() if line.startswith(f"| {method} | 2 × 1 |")]
        assert [r.split("|")[3].strip() for r in rows] == ["1", "2"], done.stdout
        for r in rows:
            cells = [c.strip() for c in r.strip("|").split("|")]
            assert all(float(v) > 0 for v in cells[3:]), r
