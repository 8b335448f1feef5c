"""A resume never destroys what it cannot reproduce: damaged checkpoints, edited configs and damaged or deleted
run tables stop it (exit 2, nothing changed); --restart moves the old files aside instead of deleting them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest

from rsd import cli
from rsd.storage.checkpoint import list_checkpoints
from rsd.storage.runlog import RunDir, RunDirError
from rsd.training.trainer import train
from tests._tiny_train import tiny_config


def snapshot(run_dir: Path) -> dict[str, bytes]:
    """Every file of the run folder (path → bytes), to show that nothing changed."""
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()
            and p.name != ".lock"}


def flip_byte(path: Path, offset: int = -100) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x01
    path.write_bytes(bytes(data))


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A finished tiny RSD run with two checkpoints and an evaluation (built once, copied per test)."""
    base = tmp_path_factory.mktemp("trained")
    return train(tiny_config(base, "rsd", epochs=4, checkpoint_every=2, eval_every=2))


@pytest.fixture
def run(trained, tmp_path) -> Path:
    import shutil

    dest = tmp_path / "runs" / trained.name
    shutil.copytree(trained, dest)
    return dest


def resume(run: Path, *extra: str) -> tuple[int, str, str]:
    proc = subprocess.run([sys.executable, "-m", "rsd", "train", "--resume", str(run), *extra],
                          capture_output=True, text=True, timeout=300)
    return proc.returncode, proc.stdout, proc.stderr


def assert_refused(run: Path, before: dict[str, bytes], *needles: str) -> str:
    code, out, err = resume(run)
    assert code == 2, out + err
    assert "Traceback" not in err and err.count("rsd: error:") == 1, err
    for needle in needles:
        assert needle in err, err
    assert snapshot(run) == before
    return err


def test_every_checkpoint_corrupt_stops_and_changes_nothing(run):
    for cp in list_checkpoints(run):
        flip_byte(cp / "replay.rsdbuf")
    before = snapshot(run)
    err = assert_refused(run, before, "no valid checkpoint", "--restart", "Nothing was changed")
    assert "epoch_000004" in err and "epoch_000002" in err  # says what it found


def test_restart_moves_the_old_run_aside_and_trains_from_epoch_0(run):
    for cp in list_checkpoints(run):
        flip_byte(cp / "replay.rsdbuf")
    old_metrics = (run / "metrics.parquet").read_bytes()
    code, out, err = resume(run, "--restart")
    assert code == 0, out + err
    discarded = [p for p in run.iterdir() if p.name.startswith("discarded-")]
    assert len(discarded) == 1 and "moved" in out and str(discarded[0]) in out
    assert (discarded[0] / "metrics.parquet").read_bytes() == old_metrics
    assert sorted(p.name for p in (discarded[0] / "checkpoints").iterdir()) == ["epoch_000002", "epoch_000004"]
    assert pl.read_parquet(run / "metrics.parquet")["epoch"].to_list() == [1, 2, 3, 4]


def test_restart_needs_resume(tmp_path, capsys):
    assert cli.main(["train", "--env", "pointmaze-large", "--method", "rsd", "--restart",
                     "--out", str(tmp_path)]) == 2
    assert "--restart needs --resume" in capsys.readouterr().err


def test_config_without_its_hash_is_refused(run):
    path = run / "config.json"
    data = json.loads(path.read_text())
    del data["config_hash"]
    data["config"]["batch_size"] = 64
    path.write_text(json.dumps(data))
    assert_refused(run, snapshot(run), "has no config_hash")


def test_config_edited_behind_its_hash_is_refused(run):
    path = run / "config.json"
    data = json.loads(path.read_text())
    data["config"]["hidden_dim"] = 64
    path.write_text(json.dumps(data))
    assert_refused(run, snapshot(run), "does not match its config")


def test_checkpoints_replaced_by_a_file_is_refused_before_training(run):
    import shutil

    shutil.rmtree(run / "checkpoints")
    (run / "checkpoints").write_text("x")
    before = snapshot(run)
    assert_refused(run, before, "checkpoints: is not a folder")
    assert pl.read_parquet(run / "metrics.parquet").height == 4


def test_checkpoints_deleted_with_rows_left_is_refused(run):
    import shutil

    shutil.rmtree(run / "checkpoints")
    (run / "checkpoints").mkdir()
    assert_refused(run, snapshot(run), "no valid checkpoint", "never written one")


@pytest.mark.parametrize("name", ["metrics.parquet", "metrics.csv", "eval.parquet", "population.parquet"])
def test_a_flipped_bit_in_a_run_table_stops_the_resume(run, name):
    flip_byte(run / name, offset=len((run / name).read_bytes()) // 2)
    assert_refused(run, snapshot(run), f"{name}: corrupt", "nothing was changed")


def test_a_deleted_metrics_parquet_stops_the_resume(run):
    (run / "metrics.parquet").unlink()
    assert_refused(run, snapshot(run), "metrics.parquet: missing")


def test_metrics_rows_missing_behind_a_checkpoint_stop_the_resume(run):
    # A file replaced with fewer rows and a matching checksum (e.g. restored from an old copy).
    from rsd.storage.runfiles import write_parquet_checked

    write_parquet_checked(run / "metrics.parquet", pl.read_parquet(run / "metrics.parquet").head(1))
    assert_refused(run, snapshot(run), "holds 1 rows of the 4 epochs")


@pytest.mark.parametrize("name", ["eval.parquet", "population.parquet"])
def test_a_truncated_evaluation_table_stops_the_resume_cleanly(run, name):
    data = (run / name).read_bytes()
    (run / name).write_bytes(data[: len(data) // 2])
    assert_refused(run, snapshot(run), name)


def test_a_truncated_file_behind_a_valid_manifest_falls_back_to_the_previous_checkpoint(run):
    newest = list_checkpoints(run)[-1]
    data = (newest / "state.pt").read_bytes()
    (newest / "state.pt").write_bytes(data[:-10])
    code, out, err = resume(run, "--steps", "1600")
    assert code == 0, out + err
    assert "skipping checkpoint" in out and "truncated" in out
    assert "resuming" in out and "from epoch 2" in out
    assert pl.read_parquet(run / "metrics.parquet")["epoch"].to_list() == list(range(1, 9))


def test_a_second_process_on_the_same_run_exits_2_naming_the_holder(run):
    with RunDir.open(run).lock("a test"):
        code, out, err = resume(run)
    assert code == 2 and "in use by pid" in err and "(a test)" in err, err
    with RunDir.open(run).lock():
        proc = subprocess.run([sys.executable, "-m", "rsd", "eval", str(run), "--no-goals", "--trajectories", "2",
                               "--no-pictures"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "in use by pid" in proc.stderr, proc.stderr


def test_the_lock_is_released_when_its_block_ends(run):
    with RunDir.open(run).lock():
        pass
    with RunDir.open(run).lock():
        with pytest.raises(RunDirError, match="in use by"), RunDir.open(run).lock():
            pass
