"""The prepared GPU check (benches/gpu_check.py) runs on the CPU at tiny sizes, so that it cannot rot before a
GPU is lent: every check passes and prints its line."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # ~80 s: every method, twice, and the CLI commands

SCRIPT = Path(__file__).resolve().parents[1] / "benches" / "gpu_check.py"


def test_the_gpu_check_passes_on_the_cpu():
    done = subprocess.run([sys.executable, str(SCRIPT), "--device", "cpu", "--tiny"], capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stdout + done.stderr[-3000:]
    lines = [line for line in done.stdout.splitlines() if line.startswith(("ok", "FAIL"))]
    names = {line.split()[1].rstrip(":") for line in lines}
    for method in ("rsd", "metra", "lsd", "diayn", "dads"):
        assert {f"train/{method}/fp32", f"train/{method}/bf16", f"agreement/{method}"} <= names
    assert {"resume", "seeds", "eval", "video", "load", "step/fp32", "step/bf16", "train/metra/compiled",
            "step/fp32/compiled", "collect/threads"} <= names
    assert all(line.startswith("ok") for line in lines), done.stdout
    assert done.stdout.strip().endswith("all checks passed")
