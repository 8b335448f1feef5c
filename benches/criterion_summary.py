"""Print the median of every criterion benchmark in target/criterion (after `cargo bench`).

    python benches/criterion_summary.py [target_dir]
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path


def fmt(ns: float) -> str:
    for unit, scale in (("s", 1e9), ("ms", 1e6), ("µs", 1e3)):
        if ns >= scale:
            return f"{ns / scale:.3g} {unit}"
    return f"{ns:.3g} ns"


def main() -> None:
    target = Path(sys.argv[1] if len(sys.argv) > 1 else os.environ.get("CARGO_TARGET_DIR", "target")) / "criterion"
    for est in sorted(target.glob("**/new/estimates.json")):
        bench = json.loads((est.parent / "benchmark.json").read_text())
        median = json.loads(est.read_text())["median"]["point_estimate"]
        print(f"{bench['full_id']:45s} {fmt(median):>10s}")


if __name__ == "__main__":
    main()
