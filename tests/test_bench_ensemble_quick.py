"""benches/python/bench_ensemble.py runs and prints its table (a smoke test; the numbers are not asserted)."""

from _bench_scripts import run_bench, table_rows


def test_quick_run_prints_a_row_per_n():
    result = run_bench("bench_ensemble.py", "--quick")
    assert result.returncode == 0, result.stderr
    rows = [table_rows(result.stdout, str(n)) for n in (1, 2)]
    assert all(len(r) == 1 and r[0][3].endswith("×") and r[0][5].endswith("×") for r in rows), result.stdout
