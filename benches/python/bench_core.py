"""Every rsd._core operation from Python against its numpy / scipy / torch equivalent, in one run.

    python benches/python/bench_core.py            # all structures
    python benches/python/bench_core.py replay     # one of: replay seen population coverage

Numbers are medians over repeats (`time.perf_counter`); ratios > 1 mean ours is faster. The
memory check of a 3M buffer is separate: benches/python/bench_core_memory.py.
"""

from __future__ import annotations

import importlib
import os
import sys

sys.path.insert(0, os.path.dirname(__file__))
from _timing import print_table  # noqa: E402

STRUCTURES = ["replay", "seen", "population", "coverage"]


def main(argv: list[str]) -> int:
    wanted = argv or STRUCTURES
    unknown = sorted(set(wanted) - set(STRUCTURES))
    if unknown:
        print(f"unknown structure(s) {unknown}; choose from {STRUCTURES}", file=sys.stderr)
        return 2
    rows: list[dict] = []
    for name in wanted:
        rows += importlib.import_module(f"bench_core_{name}").run()
    print_table(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
