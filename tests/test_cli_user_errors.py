"""A user's mistake or a full disk ends with one `rsd: error:` line and exit 1 or 2, never a traceback, and bad
values are refused before any run folder exists."""

from __future__ import annotations

import errno
import json
import os
import shutil

import polars as pl
import pytest
from _analysis_runs import write_run

from rsd.storage.checkpoint import list_checkpoints
from rsd.storage.runfiles import sidecar
from tests._cli_helpers import one_error_line, run_main
from tests._tiny_train import tiny_config

BASE = ["train", "--env", "pointmaze-large", "--method", "metra"]




@pytest.mark.parametrize("args, needle", [
    (["--seed", "99999999999999999999999"], "seed must be < 2**32"),
    (["--set", "seed=1e30"], "seed must be < 2**32"),
    (["--steps", "1e30"], "total_env_steps must be <="),
    (["--set", "hidden_dim=1e7"], "hidden_dim = 10000000"),
    (["--set", "buffer_size=1e12", "--steps", "1e12"], "buffer_size = 1000000000000"),
    (["--set", "max_path_length=1e20"], "must be <= 2**53"),
])
def test_out_of_range_values_exit_2_before_a_folder_exists(tmp_path, capsys, args, needle):
    out = tmp_path / "runs"
    code, _, err = run_main([*BASE, *args, "--out", out], capsys)
    assert code == 2
    assert needle in one_error_line(err)
    assert not out.exists()


def test_memory_messages_say_how_much(tmp_path, capsys):
    code, _, err = run_main([*BASE, "--set", "hidden_dim=1e7", "--out", tmp_path / "runs"], capsys)
    line = one_error_line(err)
    assert code == 2 and "would need" in line and "this machine's memory" in line and "iB" in line


@pytest.mark.parametrize("layout", ["file", "below-a-file"])
def test_an_out_that_is_a_file_exits_2(tmp_path, capsys, layout):
    (tmp_path / "afile").write_text("x")
    out = tmp_path / "afile" if layout == "file" else tmp_path / "afile" / "sub"
    code, _, err = run_main([*BASE, "--out", out], capsys)
    assert code == 2 and "is a file, not a folder" in one_error_line(err)
    code, _, err = run_main(["sweep", "--env", "pointmaze-large", "--method", "metra", "--dry-run", "--out", out],
                            capsys)
    assert code == 2 and "is a file, not a folder" in one_error_line(err)


def test_a_read_only_out_exits_2(tmp_path, capsys, monkeypatch):
    # os.access is what reports a read-only mount or folder (also for root, who ignores permission bits).
    out = tmp_path / "ro"
    out.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if str(p) == str(out) else real_access(p, mode))
    code, _, err = run_main([*BASE, "--out", out / "runs"], capsys)
    assert code == 2 and "not writable" in one_error_line(err)
    assert not (out / "runs").exists()


def test_a_huge_seed_range_is_refused_quickly(tmp_path, capsys):
    code, _, err = run_main(["sweep", "--env", "pointmaze-large", "--method", "metra", "--seeds", "0-100000000",
                             "--dry-run", "--out", tmp_path], capsys)
    assert code == 2 and "at most 100,000 runs" in one_error_line(err)


def test_a_corrupt_device_in_config_json_names_the_field(tmp_path, capsys):
    from rsd.training.trainer import train

    run = train(tiny_config(tmp_path, "metra", epochs=1, checkpoint_every=1))
    data = json.loads((run / "config.json").read_text())
    data["config"]["device"] = "9pu"
    (run / "config.json").write_text(json.dumps(data))
    code, _, err = run_main(["eval", run, "--no-goals", "--trajectories", "1", "--no-pictures"], capsys)
    line = one_error_line(err)
    assert code == 2 and "config.json" in line and "device" in line and "9pu" in line and "state.pt" not in line


@pytest.mark.parametrize("code_", [errno.ENOSPC, errno.EROFS])
def test_a_full_or_read_only_disk_during_a_checkpoint_is_one_line_and_the_last_checkpoint_is_kept(
        tmp_path, capsys, monkeypatch, code_):
    """The second checkpoint's write fails as torch.save reports it (a RuntimeError from its C++ writer)."""
    import torch

    cfg = tiny_config(tmp_path, "metra", epochs=4, checkpoint_every=2)
    args = [*BASE, "--seed", cfg.seed, "--steps", cfg.total_env_steps, "--out", cfg.out]
    for key in ("trajectories_per_epoch", "max_path_length", "min_buffer_size", "buffer_size", "batch_size",
                "hidden_dim", "grad_steps_per_epoch", "checkpoint_every", "eval_every", "torch_threads"):
        args += ["--set", f"{key}={getattr(cfg, key)}"]
    real_save, calls = torch.save, []

    def failing_save(obj, f, *a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError(f"[enforce fail at inline_container.cc:671] . PytorchStreamWriter failed writing "
                               f"file data/0: file write failed, {os.strerror(code_)}")
        return real_save(obj, f, *a, **k)

    monkeypatch.setattr(torch, "save", failing_save)
    code, _, err = run_main(args, capsys)
    line = one_error_line(err)
    assert code == 1
    assert os.strerror(code_).lower() in line and "epoch_000002, is kept" in line and "rsd train --resume" in line
    (run,) = (tmp_path / "runs").iterdir()
    assert [p.name for p in list_checkpoints(run)] == ["epoch_000002"]
    assert not [p for p in (run / "checkpoints").iterdir() if p.name.startswith(".tmp")]
    monkeypatch.setattr(torch, "save", real_save)
    code, out, err = run_main(["train", "--resume", run], capsys)
    assert code == 0, err
    assert pl.read_parquet(run / "metrics.parquet")["epoch"].to_list() == [1, 2, 3, 4]


def test_analyze_warns_about_and_skips_a_table_that_fails_its_checksum(tmp_path, capsys):
    from rsd.storage.runfiles import write_parquet_checked

    root = tmp_path / "runs"
    good = write_run(root, method="rsd", seed=0, covers={1: 4.0})
    bad = write_run(root, method="rsd", seed=1, covers={1: 6.0})
    for run in (good, bad):  # give both a checksum, as the trainer writes them
        write_parquet_checked(run / "metrics.parquet", pl.read_parquet(run / "metrics.parquet"))
    data = bytearray((bad / "metrics.parquet").read_bytes())
    data[len(data) // 2] ^= 0x10
    (bad / "metrics.parquet").write_bytes(bytes(data))
    code, out, err = run_main(["analyze", root], capsys)
    assert code == 0
    assert "rsd: warning: skipped" in err and "metrics.parquet: corrupt" in err and bad.name in err
    assert "Traceback" not in err
    assert sidecar(bad / "metrics.parquet").exists()


def test_analyze_never_hands_a_damaged_file_to_polars(tmp_path, monkeypatch):
    """A bit flip can make polars abort the process; with a checksum the file never reaches it."""
    import rsd.analysis as analysis
    from rsd.storage.runfiles import write_parquet_checked

    run = write_run(tmp_path / "runs", method="rsd", seed=0, covers={1: 4.0})
    write_parquet_checked(run / "metrics.parquet", pl.read_parquet(run / "metrics.parquet"))
    data = bytearray((run / "metrics.parquet").read_bytes())
    data[20] ^= 0xFF
    (run / "metrics.parquet").write_bytes(bytes(data))
    scanned = []
    real_scan = pl.scan_parquet
    monkeypatch.setattr(pl, "scan_parquet", lambda f, *a, **k: scanned.append(f) or real_scan(f, *a, **k))
    runs = analysis.load_runs([tmp_path / "runs"])
    assert scanned == [] and len(runs.skipped) == 1


def test_stale_temporary_files_are_removed_by_the_next_resume(tmp_path):
    from rsd.training.trainer import train

    run = train(tiny_config(tmp_path, "metra", epochs=2, checkpoint_every=1))
    (run / "pictures").mkdir(exist_ok=True)
    stale = [run / ".metrics.parquet.abc.tmp", run / "pictures" / ".cover.png.xyz.tmp"]
    for p in stale:
        p.write_bytes(b"half")
    train(tiny_config(tmp_path, "metra", epochs=3, checkpoint_every=1), resume_dir=run)
    assert not any(p.exists() for p in stale)
    shutil.rmtree(run)
