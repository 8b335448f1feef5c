"""Seeds trained together in one process (rsd.training.vectorised): each seed is the run it would be alone.

* Every method, after a few epochs, logs the metrics its single run logs (the stacked step is the single
  run's arithmetic; only the order of a batched product's sums differs, so to fp32 tolerance).
* A seed's random streams do not depend on the seeds beside it: what it collects is bit-identical alone
  and among others, and its whole training is bit-identical among other seeds of the same number.
* A group killed after a checkpoint resumes every seed exactly; seeds resumed from different epochs catch
  up and finish.
* A seed whose loss goes NaN stops alone; the others finish.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from rsd.config import ConfigError
from rsd.methods.metra import METRA
from rsd.storage.checkpoint import list_checkpoints, load_checkpoint
from rsd.storage.runlog import RunDir, read_metrics
from rsd.training.trainer import TrainingDiverged, train
from rsd.training.vectorised import (
    StackedPhi,
    StackedSAC,
    check_group,
    train_group,
    train_seeds,
)
from tests._tiny_train import tiny_config

METHODS = ("rsd", "metra", "lsd", "diayn", "dads")
COMPARED = ("loss_phi", "loss_lambda", "loss_q", "loss_pi", "loss_alpha", "alpha", "q_mean", "reward_mean",
            "train_cover_coords", "env_steps", "grad_steps")


def _seeds(cfg, seeds, out):
    return [dataclasses.replace(cfg, seed=s, out=str(out)) for s in seeds]


def _columns(run_dir):
    frame = read_metrics(run_dir)
    return {c: frame[c].to_list() for c in frame.columns}


@pytest.mark.parametrize("method", METHODS)
def test_each_seed_logs_what_its_single_run_logs(tmp_path, method):
    cfg = tiny_config(tmp_path, method, epochs=4)
    single = [train(c) for c in _seeds(cfg, (3, 5), tmp_path / "single")]
    together = train_seeds(_seeds(cfg, (3, 5), tmp_path / "together"), report=lambda line: None)
    for a, b in zip(single, together, strict=True):
        ca, cb = _columns(a), _columns(b)
        assert set(ca) == set(cb)
        for name in COMPARED:
            if name in ca:
                np.testing.assert_allclose(cb[name], ca[name], rtol=1e-4, atol=1e-6, err_msg=f"{method} {name}")


def test_the_cpu_preset_stacks_rsd_and_metra_and_keeps_the_rest_per_seed(tmp_path):
    from rsd.agent import build_agent
    from rsd.config import make_config, resolve

    stacked = {}
    for method in METHODS:
        cfg = resolve(make_config("cpu", method, "pointmaze-large", hidden_dim=32))
        m, _, _ = build_agent(cfg, 4, 2, "cpu")
        stacked[method] = StackedPhi.supports(cfg, m)
    assert stacked == {"rsd": True, "metra": True, "lsd": False, "diayn": False, "dads": False}
    assert StackedSAC.supports(resolve(make_config("cpu", "lsd", "pointmaze-large")))
    assert not StackedSAC.supports(resolve(make_config("cpu", "rsd", "pointmaze-large", precision="bf16")))


def _first_paths(run_dir):
    path = list_checkpoints(run_dir)[-1]
    cfg = RunDir.open(run_dir).config
    from rsd.config import config_hash

    _, buffer = load_checkpoint(path, config_hash(cfg), expected_config=cfg)
    return buffer.get(np.arange(len(buffer)))


def test_a_seeds_collection_does_not_depend_on_the_seeds_beside_it(tmp_path):
    # Two epochs before the buffer is ready: the last checkpoint's buffer holds exactly the paths collected.
    cfg = tiny_config(tmp_path, "rsd", epochs=2, checkpoint_every=1, min_buffer_size=2_000)
    alone = train_seeds(_seeds(cfg, (3,), tmp_path / "alone"), report=lambda line: None)[0]
    among = train_seeds(_seeds(cfg, (1, 3, 8, 9), tmp_path / "among"), report=lambda line: None)[1]
    a, b = _first_paths(alone), _first_paths(among)
    assert len(a["obs"]) == 4 * 2 * 50
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    other = _first_paths(train_seeds(_seeds(cfg, (4,), tmp_path / "other"), report=lambda line: None)[0])
    assert not np.array_equal(a["actions"], other["actions"])  # and the seed matters


def test_a_seeds_training_does_not_depend_on_which_seeds_are_beside_it(tmp_path):
    cfg = tiny_config(tmp_path, "rsd", epochs=4)
    a = train_seeds(_seeds(cfg, (3, 1), tmp_path / "a"), report=lambda line: None)[0]
    b = train_seeds(_seeds(cfg, (3, 8), tmp_path / "b"), report=lambda line: None)[0]
    ca, cb = _columns(a), _columns(b)
    for name in COMPARED:
        assert ca[name] == cb[name], name


@pytest.mark.parametrize("method", ["rsd", "diayn"])  # stacked, and per seed inside the group
def test_a_group_resumed_after_a_checkpoint_continues_exactly(tmp_path, method):
    cfg = tiny_config(tmp_path, method, epochs=6, checkpoint_every=3)
    whole = train_seeds(_seeds(cfg, (0, 1), tmp_path / "whole"), report=lambda line: None)
    short = dataclasses.replace(cfg, total_env_steps=cfg.total_env_steps // 2)
    first = train_seeds(_seeds(short, (0, 1), tmp_path / "parts"), report=lambda line: None)
    resumed = train_seeds(_seeds(cfg, (0, 1), tmp_path / "parts"), first, report=lambda line: None)
    assert resumed == first
    for a, b in zip(whole, resumed, strict=True):
        ca, cb = _columns(a), _columns(b)
        assert cb["epoch"] == list(range(6))
        for name in COMPARED:
            if name in ca:
                assert cb[name] == ca[name], name


def test_seeds_resumed_from_different_epochs_catch_up(tmp_path):
    cfg = tiny_config(tmp_path, "metra", epochs=6, checkpoint_every=3)
    short = dataclasses.replace(cfg, total_env_steps=cfg.total_env_steps // 2)
    behind = train_seeds(_seeds(short, (0,), tmp_path / "runs"), report=lambda line: None)[0]
    ahead = train_seeds(_seeds(cfg, (1,), tmp_path / "runs"), report=lambda line: None)[0]
    train_seeds(_seeds(cfg, (0, 1), tmp_path / "runs"), [behind, ahead], report=lambda line: None)
    alone = train_seeds(_seeds(cfg, (0,), tmp_path / "alone"), report=lambda line: None)[0]
    assert _columns(behind)["epoch"] == list(range(6))
    assert _columns(behind)["loss_q"] == _columns(alone)["loss_q"]  # it trained its last 3 epochs alone
    assert _columns(ahead)["epoch"] == list(range(6))


def test_a_diverging_seed_stops_alone(tmp_path, monkeypatch):
    cfg = tiny_config(tmp_path, "lsd", epochs=5, checkpoint_every=2, grad_steps_per_epoch=2)
    real = METRA.rewards

    def rewards(self, batch):  # LSD's φ runs per seed: poison seed 1's rewards
        r = real(self, batch)
        return r * torch.nan if self.cfg.seed == 1 and self.poisoned() else r

    calls = {}

    def poisoned(self):
        calls[id(self)] = calls.get(id(self), 0) + 1
        return calls[id(self)] > 2 * 4  # 2 steps an epoch: from epoch 4 on

    monkeypatch.setattr(METRA, "rewards", rewards)
    monkeypatch.setattr(METRA, "poisoned", poisoned, raising=False)
    lines = []
    paths, failed = train_group(_seeds(cfg, (0, 1, 2), tmp_path / "runs"), report=lines.append)
    assert list(failed) == [1]
    assert isinstance(failed[1], TrainingDiverged) and "non-finite q loss" in str(failed[1])
    assert any(line.startswith("seed 1 stopped") for line in lines)
    assert _columns(paths[0])["epoch"] == list(range(5)) and _columns(paths[2])["epoch"] == list(range(5))
    assert _columns(paths[1])["epoch"] == list(range(4))  # its last good checkpoint and rows are kept
    assert list_checkpoints(paths[1])[-1].name == "epoch_000004"
    with pytest.raises(TrainingDiverged):
        train_seeds(_seeds(cfg, (1,), tmp_path / "again"), report=lines.append)


def test_a_group_must_share_its_configuration(tmp_path):
    cfg = tiny_config(tmp_path, "rsd")
    with pytest.raises(ConfigError, match="differs from seed 0 in batch_size"):
        check_group([dataclasses.replace(cfg, seed=0), dataclasses.replace(cfg, seed=1, batch_size=64)])
    with pytest.raises(ConfigError, match="each seed may appear once"):
        check_group([dataclasses.replace(cfg, seed=2), dataclasses.replace(cfg, seed=2)])
    with pytest.raises(ConfigError, match="at most 64"):
        check_group([dataclasses.replace(cfg, seed=s) for s in range(65)])
    assert not (tmp_path / "runs").exists()  # refused before anything was written
