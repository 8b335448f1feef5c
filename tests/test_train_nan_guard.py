"""A NaN loss stops the run with a message naming the loss and the epoch, keeps the last good
checkpoint, and the CLI exits non-zero."""

from __future__ import annotations

import pytest
import torch

from rsd import cli
from rsd.methods.metra import METRA
from rsd.storage.checkpoint import list_checkpoints
from rsd.training.trainer import TrainingDiverged, train
from tests._tiny_train import tiny_config


def poison_rewards_from(epoch_call: int, monkeypatch) -> None:
    """Make METRA's rewards NaN from the `epoch_call`-th call on (the SAC critic loss then goes NaN)."""
    real = METRA.rewards
    calls = {"n": 0}

    def rewards(self, batch):
        calls["n"] += 1
        r = real(self, batch)
        return r * torch.nan if calls["n"] > epoch_call else r

    monkeypatch.setattr(METRA, "rewards", rewards)


def test_nan_loss_stops_with_a_clear_message_and_keeps_the_checkpoint(tmp_path, monkeypatch):
    cfg = tiny_config(tmp_path, "metra", epochs=8, checkpoint_every=2, grad_steps_per_epoch=2)
    poison_rewards_from(2 * 5, monkeypatch)  # NaN from the 6th epoch (index 5) on
    with pytest.raises(TrainingDiverged, match=r"non-finite q loss in epoch 6 "):  # epochs count from 1
        train(cfg)
    run_dir = next((tmp_path / "runs").iterdir())
    assert [p.name for p in list_checkpoints(run_dir)][-1] == "epoch_000004"


def test_cli_exits_non_zero_on_divergence(tmp_path, monkeypatch, capsys):
    poison_rewards_from(0, monkeypatch)
    code = cli.main(["train", "--env", "pointmaze-large", "--method", "metra", "--out", str(tmp_path),
                     "--steps", "400", "--set", "trajectories_per_epoch=4", "--set", "max_path_length=50",
                     "--set", "min_buffer_size=200", "--set", "batch_size=32", "--set", "hidden_dim=32",
                     "--set", "grad_steps_per_epoch=2", "--set", "eval_every=0"])
    assert code == 1
    assert "non-finite q loss" in capsys.readouterr().err
