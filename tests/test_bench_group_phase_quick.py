"""benches/python/bench_group_phase.py times a group's gradient phase and prints one positive number per phase
for each N; a bad argument is a one-line error, not a traceback."""

import math

from _bench_scripts import run_bench, table_rows


def test_quick_prints_a_positive_time_for_every_phase_and_group_size():
    result = run_bench("bench_group_phase.py", "--quick", "--method", "dads", "--ns", "1,2", "--steps", "2",
                       "--phases", "2")
    assert result.returncode == 0, result.stderr
    for n in ("1", "2"):
        (row,) = table_rows(result.stdout, n)
        phases = [float(t) for t in row[1].split(" / ")]
        assert len(phases) == 2 and all(t > 0 and math.isfinite(t) for t in phases), row
        assert float(row[2]) == min(phases)


def test_a_bad_argument_is_a_short_error():
    result = run_bench("bench_group_phase.py", "--quick", "--ns", "0")
    assert result.returncode == 2 and "bench_group_phase:" in result.stderr and "Traceback" not in result.stderr
