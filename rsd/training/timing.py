"""Seconds per part of an epoch, for the metrics' ``time_*`` columns (the loop names a part once per call)."""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager


class PartTimes:
    """Accumulates wall-clock seconds per named part: ``with times.part("collect"): ...``.

    Parts listed at construction start at 0.0, so they appear in :meth:`row` even when they never ran (the
    gradient-step parts before the buffer is ready).
    """

    def __init__(self, parts: Iterable[str] = ()) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(parts, 0.0)

    @contextmanager
    def part(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start

    def row(self) -> dict[str, float]:
        """``{"time_<part>": seconds}`` in the order the parts were first named."""
        return {f"time_{name}": value for name, value in self.seconds.items()}
