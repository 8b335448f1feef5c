"""A killed run resumes from its last checkpoint and reproduces the uninterrupted run exactly (CPU)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest

from rsd.training.trainer import train
from tests._tiny_train import tiny_config

NONDETERMINISTIC = ("time_", "wall_time")


def comparable(run_dir: Path) -> pl.DataFrame:
    df = pl.read_parquet(run_dir / "metrics.parquet")
    return df.select([c for c in df.columns if not c.startswith(NONDETERMINISTIC)])


@pytest.mark.parametrize("method", ["rsd", "metra"])
def test_stop_and_resume_matches_uninterrupted(tmp_path, method):
    full = train(tiny_config(tmp_path / "a", method, epochs=6))
    first = train(tiny_config(tmp_path / "b", method, epochs=3))
    resumed = train(tiny_config(tmp_path / "b", method, epochs=6), resume_dir=first)
    assert resumed == first
    a, b = comparable(full), comparable(resumed)
    assert a.height == b.height == 6
    assert a.equals(b), f"metrics differ:\n{a}\n{b}"


def test_training_in_two_calls_draws_what_one_call_draws(tmp_path):
    """Trainer.run(3) then run(6) trains as run(6) does: the run's random stream goes on between the calls
    (it must not start again from torch's global state, which the run leaves untouched)."""
    from rsd.config import resolve
    from rsd.storage.runlog import RunDir
    from rsd.training.trainer import open_trainer

    def trainer(root):
        cfg = resolve(tiny_config(root, "metra", epochs=6))
        return open_trainer(cfg, RunDir.create(cfg), resume=False, restart=False)

    one, two = trainer(tmp_path / "a"), trainer(tmp_path / "b")
    one.run(6)
    two.run(3)
    two.run(6)
    a, b = comparable(one.run_dir.path), comparable(two.run_dir.path)
    assert a.height == b.height == 6
    assert a.equals(b), f"metrics differ:\n{a}\n{b}"


def kitchen_config(tmp_path, method: str, epochs: int, **overrides):
    """A tiny discrete-skill kitchen run (state observations unless overridden)."""
    return dataclasses.replace(tiny_config(tmp_path, method, epochs=epochs), env="kitchen", skill_type="discrete",
                               skill_dim=4, **overrides)


@pytest.mark.parametrize(("method", "obs_type", "control"), [
    ("rsd", "state", "end_effector"), ("metra", "pixels", "end_effector"), ("metra", "state", "joint_velocity")])
def test_a_discrete_kitchen_run_resumes_exactly(tmp_path, method, obs_type, control):
    # rsd: the discrete generator's softmax, optimiser and snapshot; metra on pixels: the CNN encoders; both
    # controls (the end-effector one keeps the mocap in the simulator's state).
    small = {"trajectories_per_epoch": 2, "max_path_length": 5, "min_buffer_size": 10, "batch_size": 4,
             "hidden_dim": 8, "grad_steps_per_epoch": 2} if obs_type == "pixels" else {}
    per_epoch = 10 if obs_type == "pixels" else 200

    def cfg(root, epochs):
        return kitchen_config(root, method, epochs, obs_type=obs_type, frame_stack=1, kitchen_control=control,
                              total_env_steps=epochs * per_epoch, **small)

    full = train(cfg(tmp_path / "a", 5))
    first = train(cfg(tmp_path / "b", 3))
    resumed = train(cfg(tmp_path / "b", 5), resume_dir=first)
    a, b = comparable(full), comparable(resumed)
    assert a.height == b.height == 5
    if method == "rsd":
        assert a["stage_boundary"].sum() >= 2  # the generator's stages ran on both sides of the resume
    assert a.equals(b), f"metrics differ:\n{a}\n{b}"


def test_sigkill_mid_run_loses_at_most_the_epochs_since_the_checkpoint(tmp_path):
    cfg = tiny_config(tmp_path, "rsd", epochs=40, checkpoint_every=3)
    sets = [f"{k}={getattr(cfg, k)}" for k in (
        "trajectories_per_epoch", "max_path_length", "min_buffer_size", "buffer_size", "batch_size",
        "hidden_dim", "grad_steps_per_epoch", "population_size", "gen_steps", "stage_repeat",
        "checkpoint_every", "eval_every", "torch_threads")]
    args = [sys.executable, "-m", "rsd", "train", "--env", "pointmaze-large", "--method", "rsd", "--preset", "cpu",
            "--seed", str(cfg.seed), "--steps", str(cfg.total_env_steps), "--out", str(tmp_path / "runs")]
    for s in sets:
        args += ["--set", s]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    runs = tmp_path / "runs"
    deadline = time.time() + 120
    while time.time() < deadline:
        found = list(runs.glob("*/checkpoints/epoch_000003/manifest.json"))
        if found:
            break
        time.sleep(0.02)
    else:
        proc.kill()
        pytest.fail(f"no checkpoint appeared: {proc.communicate()[0].decode()[-2000:]}")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    run_dir = found[0].parents[2]
    assert proc.returncode == -signal.SIGKILL
    resumed = subprocess.run([sys.executable, "-m", "rsd", "train", "--resume", str(run_dir), "--steps",
                              str(cfg.total_env_steps)], capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    assert "resuming" in resumed.stdout
    df = pl.read_parquet(run_dir / "metrics.parquet")
    assert df["epoch"].to_list() == list(range(1, 41))
    assert json.loads((run_dir / "config.json").read_text())["config"]["method"] == "rsd"
    # The killed-and-resumed run equals an uninterrupted one, epoch for epoch.
    uninterrupted = train(tiny_config(tmp_path / "clean", "rsd", epochs=40, checkpoint_every=3))
    assert comparable(uninterrupted).equals(comparable(run_dir))
