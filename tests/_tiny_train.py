"""Tiny training configurations for the trainer tests (seconds per run on 2 cores)."""

from __future__ import annotations

from rsd.config import make_config


def tiny_config(tmp_path, method: str = "rsd", epochs: int = 6, **overrides):
    """pointmaze-large, 4 paths of 50 steps per epoch, updates from epoch 1, RSD stages every epoch."""
    per_epoch = 4 * 50
    fields = dict(
        out=str(tmp_path / "runs"),
        trajectories_per_epoch=4,
        max_path_length=50,
        total_env_steps=epochs * per_epoch,
        min_buffer_size=per_epoch,
        buffer_size=5_000,
        batch_size=32,
        hidden_dim=32,
        grad_steps_per_epoch=4,
        population_size=3,
        gen_steps=5,
        stage_repeat=1,
        checkpoint_every=3,
        eval_every=0,
        torch_threads=1,
        seed=3,
    )
    fields.update(overrides)
    return make_config("cpu", method, "pointmaze-large", **fields)
