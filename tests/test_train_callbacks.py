"""``rsd.train(cfg, callbacks=[...])``: each epoch's row reaches the callbacks, a callback can stop the run early with
a checkpoint of that epoch, and the run then resumes to the same numbers as one never stopped."""

from __future__ import annotations

import polars as pl
import pytest

import rsd
from rsd.storage.checkpoint import list_checkpoints
from tests._tiny_train import tiny_config

NONDETERMINISTIC = ("time_", "wall_time")


def comparable(run_dir) -> pl.DataFrame:
    df = pl.read_parquet(run_dir / "metrics.parquet")
    return df.select([c for c in df.columns if not c.startswith(NONDETERMINISTIC)])


class Recorder(rsd.Callback):
    def __init__(self) -> None:
        self.seen: list[rsd.EpochEnd] = []

    def on_epoch_end(self, epoch: rsd.EpochEnd) -> None:
        self.seen.append(epoch)


def test_every_epoch_reaches_the_callbacks_with_its_row(tmp_path):
    recorder, steps = Recorder(), []
    run = rsd.train(tiny_config(tmp_path, "metra", epochs=4, eval_every=2),
                    callbacks=[recorder, lambda e: steps.append(e.env_steps)])
    assert [e.epoch for e in recorder.seen] == [1, 2, 3, 4] and {e.epochs for e in recorder.seen} == {4}
    assert steps == [200, 400, 600, 800] and [e.evaluated for e in recorder.seen] == [False, True, False, True]
    logged = pl.read_parquet(run / "metrics.parquet")
    assert [e.row["reward_mean"] for e in recorder.seen[1:]] == logged["reward_mean"].to_list()[1:]
    assert "eval_cover_coords_authors" in recorder.seen[1].row and recorder.seen[0].run_dir == run
    with pytest.raises(TypeError):
        recorder.seen[0].row["reward_mean"] = 0.0  # type: ignore[index]  # a read-only view


@pytest.mark.parametrize("method", ["rsd", "metra"])
def test_a_callback_stops_the_run_checkpointed_and_a_resume_reproduces_the_whole_run(tmp_path, method):
    whole = rsd.train(tiny_config(tmp_path / "whole", method, epochs=6))
    stopped = rsd.train(tiny_config(tmp_path / "stopped", method, epochs=6),
                        callbacks=[lambda e: e.epoch < 2])  # False after epoch 2: not a checkpoint epoch (3)
    assert comparable(stopped).height == 2
    assert [p.name for p in list_checkpoints(stopped)][-1].endswith("2")
    resumed = rsd.train(tiny_config(tmp_path / "stopped", method, epochs=6), resume_dir=stopped)
    assert resumed == stopped
    assert comparable(whole).equals(comparable(resumed))


def test_stop_at_reward_stops_once_the_reward_is_reached(tmp_path):
    run = rsd.train(tiny_config(tmp_path, "metra", epochs=6), callbacks=[rsd.StopAtReward(-1e9)])
    assert comparable(run).height == 1


def test_a_callback_that_is_not_callable_is_refused_before_a_run_folder_exists(tmp_path):
    with pytest.raises(TypeError, match=r"callbacks\[0\]"):
        rsd.train(tiny_config(tmp_path, "metra", epochs=2), callbacks=[42])
    assert not (tmp_path / "runs").exists()


def test_the_trainer_has_everything_the_epoch_end_hooks_use(tmp_path):
    import dataclasses
    import typing

    from rsd.config import resolve
    from rsd.storage.runlog import RunDir
    from rsd.training import hooks
    from rsd.training.trainer import open_trainer

    cfg = resolve(tiny_config(tmp_path, "metra", epochs=1))
    trainer = open_trainer(cfg, RunDir.create(cfg), resume=False, restart=False)
    try:
        assert isinstance(trainer, hooks.Trainer)
        members = typing.get_type_hints(hooks.Trainer)
        assert {"cfg", "run_dir", "metrics", "epoch"} <= set(members)
        # The check can fail: an object without one of the members is not a hooks.Trainer.
        lacking = dataclasses.make_dataclass("Lacking", [(name, object) for name in members if name != "epoch"])
        partial = lacking(**{name: getattr(trainer, name) for name in members if name != "epoch"})
        partial.checkpoint = trainer.checkpoint
        assert not isinstance(partial, hooks.Trainer)
    finally:
        trainer.collector.close()
