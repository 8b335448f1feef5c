"""benches/python/bench_stacked_step_profile.py profiles the stacked step and prints a row per method and N (a
smoke check; the quick numbers mean nothing)."""

from __future__ import annotations

from tests._bench_scripts import run_bench, table_rows


def test_the_table_has_a_row_per_method_and_n():
    done = run_bench("bench_stacked_step_profile.py", "--quick", timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    for method in ("rsd", "metra"):
        rows = table_rows(done.stdout, method)
        assert [r[1] for r in rows] == ["1", "2"], done.stdout
        for r in rows:
            assert float(r[2]) > 0 and 0 < float(r[3].rstrip("%")) <= 100, r
