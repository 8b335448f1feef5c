"""Running the Python benchmark scripts (benches/python/) from the tests, and reading their markdown tables."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

BENCHES = Path(__file__).resolve().parents[1] / "benches" / "python"


def run_bench(script: str, *args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``python benches/python/<script> <args>`` with this interpreter, output captured as text."""
    return subprocess.run([sys.executable, str(BENCHES / script), *args], capture_output=True, text=True,
                          timeout=timeout)


def table_rows(stdout: str, first_cell: str) -> list[list[str]]:
    """The stripped cells of every markdown table row whose first cell is ``first_cell``."""
    return [[c.strip() for c in line.strip("|").split("|")] for line in stdout.splitlines()
            if line.startswith(f"| {first_cell} ")]
