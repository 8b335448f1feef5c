"""CoverageGrid (CoverCoords, docs/reference.md §8.1) against the numpy definition."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rsd._core import CoverageGrid


def numpy_count(xy: np.ndarray, bin_size: float) -> int:
    return len(np.unique(np.floor(xy / bin_size), axis=0))


finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)


@settings(max_examples=100, deadline=None)
@given(
    xy=arrays(np.float64, st.tuples(st.integers(0, 300), st.just(2)), elements=finite),
    bin_size=st.sampled_from([1.0, 0.25, 0.5, 3.0]),
)
def test_count_equals_numpy_unique(xy, bin_size):
    grid = CoverageGrid(bin_size)
    grid.add(xy)
    assert grid.count() == (numpy_count(xy, bin_size) if len(xy) else 0)
    cells = grid.cells()
    assert cells.dtype == np.int64 and cells.shape == (grid.count(), 2)
    if len(xy):
        expected = np.unique(np.floor(xy / bin_size).astype(np.int64), axis=0)
        np.testing.assert_array_equal(cells, expected)


def test_float32_input_and_incremental_adds():
    rng = np.random.default_rng(0)
    xy = rng.uniform(-20, 20, size=(5000, 2))
    grid = CoverageGrid()
    first = grid.add(xy[:2500].astype(np.float32))
    second = grid.add(xy[2500:].astype(np.float32))
    assert first + second == grid.count() == numpy_count(xy.astype(np.float32), 1.0)
    assert len(grid) == grid.count()


def test_union_clear_copy():
    a, b = CoverageGrid(), CoverageGrid()
    a.add(np.array([[0.5, 0.5], [1.5, 0.5]]))
    b.add(np.array([[1.5, 0.7], [5.0, 5.0]]))
    c = a.copy()
    a.union(b)
    assert a.count() == 3 and c.count() == 2
    a.union(a)
    assert a.count() == 3
    a.clear()
    assert a.count() == 0 and b.count() == 2


def test_dict_roundtrip_is_json():
    g = CoverageGrid(0.5)
    g.add(np.array([[0.1, -3.3], [7.2, 2.0]]))
    d = json.loads(json.dumps(g.to_dict()))
    h = CoverageGrid.from_dict(d)
    np.testing.assert_array_equal(h.cells(), g.cells())
    assert h.bin_size == 0.5


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"format": "other", "version": 1, "bin_size": 1.0, "cells": []}, "format"),
        ({"format": "rsd.CoverageGrid", "version": 9, "bin_size": 1.0, "cells": []}, "version"),
        ({"format": "rsd.CoverageGrid", "version": 1, "cells": []}, "bin_size"),
        ({"format": "rsd.CoverageGrid", "version": 1, "bin_size": 1.0, "cells": [[1]]}, "cells"),
        ({"format": "rsd.CoverageGrid", "version": 1, "bin_size": -1.0, "cells": []}, "bin_size"),
    ],
)
def test_from_dict_refuses_bad_state(bad, match):
    with pytest.raises(ValueError, match=match):
        CoverageGrid.from_dict(bad)


@pytest.mark.parametrize("bin_size", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_bin_size(bin_size):
    with pytest.raises(ValueError, match="bin_size"):
        CoverageGrid(bin_size)


def test_bad_xy_input():
    g = CoverageGrid()
    with pytest.raises(TypeError, match="xy"):
        g.add([[0.0, 1.0]])
    with pytest.raises(TypeError, match="xy"):
        g.add(np.zeros((3, 2), dtype=np.int64))
    with pytest.raises(ValueError, match="xy"):
        g.add(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="xy"):
        g.add(np.zeros(4))
    with pytest.raises(ValueError, match="xy"):
        g.add(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match="xy"):
        g.add(np.array([[0.0, 1e300]]))
    with pytest.raises(TypeError, match="other"):
        g.union("nope")
    with pytest.raises(ValueError, match="bin_size"):
        g.union(CoverageGrid(2.0))
    assert g.count() == 0
