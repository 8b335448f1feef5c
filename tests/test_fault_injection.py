"""Fault injection: bit flips, truncations and deletions of every kind of run file, a full disk at any write,
and SIGKILL at random moments, each followed by the command a user would run next.

Every case asserts the same contract:
* the command ends with exit 0, 1 or 2, prints at most one ``rsd: error:`` line and never a traceback;
* exit 2 (the run's files are damaged) changes nothing in the run folder;
* exit 0 continues from a verified checkpoint: the rows of every epoch that checkpoint holds are the ones the
  run had before the fault, and the run reaches its last epoch;
* exit 1 (a failed write) keeps the newest checkpoint, and the next resume completes the run.

The faults are drawn from a fixed seed, so a failure reproduces. The number of cases is quoted in docs/reliability.md.
"""

from __future__ import annotations

import errno
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest

from rsd import cli
from rsd.storage.checkpoint import list_checkpoints
from rsd.training.trainer import train
from tests._tiny_train import tiny_config

SEED = 20261216
EPOCHS, RESUMED_EPOCHS = 4, 6
STEPS = RESUMED_EPOCHS * 4 * 50  # tiny_config: 4 paths of 50 steps per epoch
N_FLIPS, N_TRUNCATIONS, N_DELETIONS, N_DISK_FULL, N_KILLS = 24, 12, 8, 8, 3


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    """A tiny RSD run: 4 epochs, checkpoints at 2 and 4, evaluations (with pictures) at 2 and 4."""
    root = tmp_path_factory.mktemp("base")
    return train(tiny_config(root, "rsd", epochs=EPOCHS, checkpoint_every=2, eval_every=2))


def files_of(run: Path) -> list[Path]:
    return sorted(p for p in run.rglob("*") if p.is_file() and p.name != ".lock")


def snapshot(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in files_of(run)}


def copy_run(base: Path, dest: Path) -> Path:
    shutil.copytree(base, dest / base.name)
    return dest / base.name


def check_output(code: int, err: str) -> None:
    assert code in (0, 1, 2), (code, err)
    assert "Traceback" not in err, err
    assert err.count("rsd: error:") <= 1, err


def check_resumed(run: Path, before: pl.DataFrame, out: str) -> None:
    """A successful resume: every epoch present once, and the rows of the epochs its checkpoint holds unchanged."""
    after = pl.read_parquet(run / "metrics.parquet")
    assert after["epoch"].to_list() == list(range(1, RESUMED_EPOCHS + 1))
    found = re.search(r"resuming .* from epoch (\d+)", out)
    assert found is not None, out
    held = min(int(found.group(1)), EPOCHS)
    cols = [c for c in before.columns if not c.startswith(("time_", "wall_time"))]
    assert after.filter(pl.col("epoch") <= held).select(cols).equals(before.filter(pl.col("epoch") <= held).select(cols))


def resume(run: Path, capsys) -> tuple[int, str, str]:
    code = cli.main(["train", "--resume", str(run), "--steps", str(STEPS)])
    out, err = capsys.readouterr()
    return code, out, err


def damage_cases() -> list[tuple[str, int, float]]:
    rng = random.Random(SEED)
    cases = [("flip", rng.randrange(10**6), rng.random()) for _ in range(N_FLIPS)]
    cases += [("truncate", rng.randrange(10**6), rng.random()) for _ in range(N_TRUNCATIONS)]
    cases += [("delete", rng.randrange(10**6), 0.0) for _ in range(N_DELETIONS)]
    return cases


@pytest.mark.parametrize("kind, pick, where", damage_cases())
def test_a_damaged_file_never_costs_a_checkpointed_epoch(base_run, tmp_path, capsys, kind, pick, where):
    run = copy_run(base_run, tmp_path)
    before_metrics = pl.read_parquet(run / "metrics.parquet")
    files = files_of(run)
    target = files[pick % len(files)]
    data = bytearray(target.read_bytes())
    if kind == "flip" and data:
        bit = int(where * len(data) * 8)
        data[bit // 8] ^= 1 << (bit % 8)
        target.write_bytes(bytes(data))
    elif kind == "truncate":
        target.write_bytes(bytes(data[: int(where * len(data))]))
    else:
        target.unlink()
    damaged = snapshot(run)
    code, out, err = resume(run, capsys)
    check_output(code, err)
    assert code != 1, err  # nothing here is a failed write
    if code == 2:
        assert snapshot(run) == damaged, f"exit 2 changed the run ({kind} {target.name})"
    else:
        check_resumed(run, before_metrics, out)


def disk_full_cases() -> list[int]:
    rng = random.Random(SEED + 1)
    return sorted(rng.sample(range(1, 40), N_DISK_FULL))


@pytest.mark.parametrize("nth_write", disk_full_cases())
def test_a_full_disk_at_any_write_keeps_the_newest_checkpoint(base_run, tmp_path, capsys, monkeypatch, nth_write):
    """Every atomic rename of the run (tables, checksums, checkpoint folders) is where a full disk surfaces."""
    run = copy_run(base_run, tmp_path)
    before_metrics = pl.read_parquet(run / "metrics.parquet")
    real_replace, calls = os.replace, []

    def full_disk(src, dst, *a, **k):
        calls.append(dst)
        if len(calls) == nth_write:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(dst))
        return real_replace(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", full_disk)
    code, out, err = resume(run, capsys)
    monkeypatch.setattr(os, "replace", real_replace)
    check_output(code, err)
    if len(calls) >= nth_write:
        assert code == 1 and "no space left on device" in err and "rsd train --resume" in err, err
        assert list_checkpoints(run), "the newest checkpoint was lost"
        code, out, err = resume(run, capsys)
        check_output(code, err)
    assert code == 0, err
    check_resumed(run, before_metrics, out)


@pytest.mark.parametrize("delay", sorted(random.Random(SEED + 2).uniform(2.0, 12.0) for _ in range(N_KILLS)))
def test_sigkill_at_a_random_moment_then_resume_completes_the_run(tmp_path, delay):
    cfg = tiny_config(tmp_path, "rsd", epochs=12, checkpoint_every=2, eval_every=3)
    args = [sys.executable, "-m", "rsd", "train", "--env", "pointmaze-large", "--method", "rsd",
            "--seed", str(cfg.seed), "--steps", str(cfg.total_env_steps), "--out", cfg.out]
    for key in ("trajectories_per_epoch", "max_path_length", "min_buffer_size", "buffer_size", "batch_size",
                "hidden_dim", "grad_steps_per_epoch", "population_size", "gen_steps", "stage_repeat",
                "checkpoint_every", "eval_every", "torch_threads"):
        args += ["--set", f"{key}={getattr(cfg, key)}"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    time.sleep(delay)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    runs = list(Path(cfg.out).iterdir()) if Path(cfg.out).exists() else []
    if not runs:  # killed before the folder existed: nothing to lose
        return
    (run,) = runs
    before = {p.name for p in list_checkpoints(run)}
    resumed = subprocess.run([sys.executable, "-m", "rsd", "train", "--resume", str(run), "--restart"],
                             capture_output=True, text=True, timeout=600)
    check_output(resumed.returncode, resumed.stderr)
    assert resumed.returncode == 0, resumed.stderr
    assert pl.read_parquet(run / "metrics.parquet")["epoch"].to_list() == list(range(1, 13))
    after = {p.name for p in list_checkpoints(run)}
    assert max(before, default="") <= max(after)


def _group_columns(run: Path) -> dict[str, list]:
    frame = pl.read_parquet(run / "metrics.parquet")
    return {c: frame[c].to_list() for c in frame.columns if not c.startswith(("time_", "wall_time"))}


def test_a_group_killed_between_its_seeds_checkpoints_resumes_exactly(tmp_path):
    """The kill point between one seed's checkpoint and the next seed's: `rsd train --seeds 0-2` killed just after
    seed 0 wrote its epoch-9 checkpoint, before seeds 1 and 2 wrote theirs. The resumed group must be the
    uninterrupted group, bit for bit, on every seed (every logged column, the evaluations included)."""
    import dataclasses

    from rsd.training.vectorised import train_seeds

    cfg = tiny_config(tmp_path, "rsd", epochs=12, checkpoint_every=3, eval_every=3)

    def group(c, out, resume=None):
        cfgs = [dataclasses.replace(c, seed=s, out=str(out)) for s in (0, 1, 2)]
        return train_seeds(cfgs, resume, report=lambda line: None)

    whole = group(cfg, tmp_path / "whole")
    at6 = dataclasses.replace(cfg, total_env_steps=6 * 4 * 50)
    at9 = dataclasses.replace(cfg, total_env_steps=9 * 4 * 50)
    parts = group(at6, tmp_path / "parts")
    saved = tmp_path / "at-epoch-6"
    for run in parts[1:]:
        shutil.copytree(run, saved / run.name)
    group(at9, tmp_path / "parts", parts)
    for run in parts[1:]:  # seeds 1 and 2 as the kill left them: their epoch-9 checkpoint was never written
        shutil.rmtree(run)
        shutil.copytree(saved / run.name, run)
    assert [max(p.name for p in list_checkpoints(r)) for r in parts] == ["epoch_000009", "epoch_000006", "epoch_000006"]
    lines: list[str] = []
    resumed = train_seeds([dataclasses.replace(cfg, seed=s, out=str(tmp_path / "parts")) for s in (0, 1, 2)],
                          parts, report=lines.append)
    assert any("resuming every seed from epoch 6" in line for line in lines), lines
    for a, b in zip(whole, resumed, strict=True):
        assert _group_columns(b) == _group_columns(a), b.name
        for table in ("eval.parquet", "population.parquet"):
            cols = [c for c in pl.read_parquet(a / table).columns if not c.startswith("time") and c not in ("run", "evaluated_at")]
            assert pl.read_parquet(b / table).select(cols).equals(pl.read_parquet(a / table).select(cols)), table
