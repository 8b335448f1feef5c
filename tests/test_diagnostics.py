"""The per-epoch diagnostics: representation spread and effective rank, population weight evenness."""

from __future__ import annotations

import math

import numpy as np
import polars as pl

from rsd.training.diagnostics import representation_spread, weight_evenness
from rsd.training.trainer import train
from tests._tiny_train import tiny_config


def test_effective_rank_tells_a_line_from_a_plane():
    rng = np.random.default_rng(0)
    t = rng.normal(size=(200, 1))
    line = np.hstack([t, 2 * t])
    plane = rng.normal(size=(200, 2))
    assert representation_spread(line)["repr_effective_rank"] < 1.01
    assert representation_spread(plane)["repr_effective_rank"] > 1.9
    assert math.isclose(representation_spread(np.array([[0.0, 0.0], [2.0, 0.0]]))["repr_extent"], 1.0)
    assert math.isnan(representation_spread(np.zeros((1, 2)))["repr_extent"])


def test_weight_evenness_is_one_for_uniform_weights():
    assert math.isclose(weight_evenness([0.25] * 4), 1.0)
    assert weight_evenness([0.97, 0.01, 0.01, 0.01]) < 0.2
    assert math.isnan(weight_evenness([1.0]))


def test_training_logs_them_every_epoch(tmp_path):
    run = train(tiny_config(tmp_path, "rsd", epochs=4))
    frame = pl.read_parquet(run / "metrics.parquet")
    assert frame["repr_extent"].null_count() == 0 and (frame["repr_effective_rank"] <= 2.0 + 1e-9).all()
    assert "population_weight_evenness" in frame.columns
