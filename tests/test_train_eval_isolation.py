"""Evaluating during training never changes the training itself (its own env, skill and torch streams)."""

from __future__ import annotations

import polars as pl

from rsd.training.trainer import train
from tests._tiny_train import tiny_config


def training_columns(run) -> pl.DataFrame:
    df = pl.read_parquet(run / "metrics.parquet")
    return df.select([c for c in df.columns if not c.startswith(("time_", "wall_time", "eval_"))])


def test_evaluation_frequency_does_not_change_training(tmp_path):
    quiet = train(tiny_config(tmp_path / "a", "rsd", epochs=4, eval_every=0))
    evaluated = train(tiny_config(tmp_path / "b", "rsd", epochs=4, eval_every=1))
    covers = pl.read_parquet(evaluated / "metrics.parquet")["eval_cover_coords_authors"].to_list()
    assert len(covers) == 4 and all(c is not None and c > 0 for c in covers)
    assert training_columns(quiet).equals(training_columns(evaluated))
