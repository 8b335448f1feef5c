"""`--tensorboard` writes TensorBoard event files into the run folder."""

from __future__ import annotations

from rsd.training.trainer import train
from tests._tiny_train import tiny_config


def test_tensorboard_event_files_are_written(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = train(tiny_config(tmp_path, "metra", epochs=2, tensorboard=True))
    events = list(run.rglob("events.out.tfevents.*"))
    assert events, f"no event files under {run}"
    acc = EventAccumulator(str(events[0].parent))
    acc.Reload()
    assert "loss_q" in acc.Tags()["scalars"]
    assert [e.step for e in acc.Scalars("env_steps")] == [200, 400]
