"""benches/python/bench_paired_phi.py at a tiny width: a row per φ mode, finite times, paired beats plain."""

import math
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "benches" / "python" / "bench_paired_phi.py"


def test_tiny_run_prints_a_row_per_mode_and_the_paired_error_is_smaller():
    proc = subprocess.run([sys.executable, str(SCRIPT), "--widths", "32", "--repeats", "1", "--threads", "1"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in proc.stdout.splitlines()
            if line.startswith("| 32 ")]
    modes = {r[1]: r for r in rows}
    assert set(modes) == {"fp32", "plain", "paired"}
    for r in rows:
        assert math.isfinite(float(r[2])) and float(r[2]) > 0
    error = {m: float(r[4].rstrip(" %")) for m, r in modes.items()}
    assert error["fp32"] < 0.1 and error["paired"] < 10 < error["plain"], error
