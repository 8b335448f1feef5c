"""The epoch's part timer: listed parts start at 0, repeated parts accumulate, exceptions still count."""

import time

import pytest

from rsd.training.timing import PartTimes


def test_parts_accumulate_and_listed_parts_appear_even_unused():
    times = PartTimes(("collect", "sac"))
    for _ in range(3):
        with times.part("collect"):
            time.sleep(0.01)
    row = times.row()
    assert list(row) == ["time_collect", "time_sac"]
    assert row["time_sac"] == 0.0 and 0.03 <= row["time_collect"] < 1.0


def test_a_part_that_raises_is_still_timed():
    times = PartTimes()
    with pytest.raises(RuntimeError), times.part("generator"):
        time.sleep(0.01)
        raise RuntimeError("boom")
    assert times.row()["time_generator"] >= 0.01
