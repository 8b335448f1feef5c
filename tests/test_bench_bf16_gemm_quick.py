"""benches/python/bench_bf16_gemm.py at a tiny width: every layer × product gets a row of finite times."""

import math

from _bench_scripts import run_bench, table_rows


def test_tiny_run_prints_every_layer_and_product():
    proc = run_bench("bench_bf16_gemm.py", "--widths", "16", "--ks", "2,4", "--repeats", "1")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = table_rows(proc.stdout, "16")
    layers = {r[1] for r in rows}
    assert layers == {"hidden 16→16", "first 2→16", "first 4→16", "head 16→2", "head 16→4"}
    assert len(rows) == 3 * len(layers) and {r[2] for r in rows} == {"forward", "dW", "dx"}
    for r in rows:
        fp32, bf16, ratio = float(r[3]), float(r[4]), float(r[5])
        assert math.isfinite(fp32) and math.isfinite(bf16) and fp32 > 0 and bf16 > 0
        assert math.isfinite(ratio) and ratio > 0  # of the unrounded times, so not re-derived here


def test_bad_arguments_are_refused():
    proc = run_bench("bench_bf16_gemm.py", "--ks", "4,x", timeout=120)
    assert proc.returncode != 0 and "comma-separated" in proc.stderr
