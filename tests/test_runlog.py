"""Run folders, metrics files, TensorBoard availability and the progress bar."""

import datetime as dt
import io
import json
import os

import numpy as np
import polars as pl
import pytest
import torch

import rsd
from rsd import config as C
from rsd.storage import runlog
from rsd.storage.runlog import MetricsLog, Progress, RunDir, RunDirError

NOW = dt.datetime(2025, 3, 4, 5, 6, 7)


def make_cfg(tmp_path, **kw):
    return C.make_config("cpu", "rsd", "pointmaze-large", out=str(tmp_path / "runs"), **kw)


# ---------------------------------------------------------------- run folder


def test_run_folder_name_and_config_json(tmp_path):
    run = RunDir.create(make_cfg(tmp_path, seed=7), now=NOW)
    assert run.path == tmp_path / "runs" / "pointmaze-large__rsd__7__20250304-050607"
    data = json.loads((run.path / "config.json").read_text())
    assert data["rsd_version"] == rsd.__version__
    assert data["torch_version"] == str(torch.__version__)
    assert data["config"]["skill_dim"] == 2  # resolved before writing
    assert data["config_hash"] == C.config_hash(make_cfg(tmp_path, seed=7)) == run.config_hash
    assert (run.path / "checkpoints").is_dir()
    assert [p.name for p in run.path.iterdir() if p.name.startswith(".")] == []  # no temp files left


def test_run_folder_collisions_get_a_suffix(tmp_path):
    paths = [RunDir.create(make_cfg(tmp_path), now=NOW).path for _ in range(3)]
    base = "pointmaze-large__rsd__0__20250304-050607"
    assert [p.name for p in paths] == [base, f"{base}-2", f"{base}-3"]


def test_create_validates_first_and_writes_nothing(tmp_path):
    with pytest.raises(C.ConfigError):
        RunDir.create(make_cfg(tmp_path, batch_size=0))
    assert not (tmp_path / "runs").exists()


def test_open_round_trips(tmp_path):
    run = RunDir.create(make_cfg(tmp_path, seed=2), now=NOW)
    again = RunDir.open(run.path)
    assert again.config == run.config and again.config_hash == run.config_hash
    assert again.info["rsd_version"] == rsd.__version__


def test_open_errors(tmp_path):
    with pytest.raises(RunDirError, match="does not exist"):
        RunDir.open(tmp_path / "missing")
    with pytest.raises(RunDirError, match="config.json: missing"):
        RunDir.open(tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(RunDirError, match="unreadable"):
        RunDir.open(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"config": {"seed": "x"}}))
    with pytest.raises(RunDirError, match="seed must be an integer"):
        RunDir.open(tmp_path)


def test_atomic_write_leaves_old_file_when_the_writer_fails(tmp_path):
    target = tmp_path / "f.txt"
    runlog.atomic_write_bytes(target, b"old")

    def failing(f):
        f.write(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        runlog.atomic_write(target, failing)
    assert target.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["f.txt"]


# ---------------------------------------------------------------- metrics


def test_metrics_round_trip_with_differing_keys(tmp_path):
    log = MetricsLog(tmp_path)
    log.append({"epoch": 1, "env_steps": 4800})
    log.append({"epoch": 2, "env_steps": 9600, "loss_q": np.float32(0.5), "alpha": torch.tensor(0.01)})
    log.append({"epoch": 3, "env_steps": 14400, "cover": 12, "note": "eval"})
    parquet = pl.read_parquet(tmp_path / "metrics.parquet")
    csv = pl.read_csv(tmp_path / "metrics.csv")
    assert parquet.columns == ["epoch", "env_steps", "loss_q", "alpha", "cover", "note"]
    assert parquet["epoch"].to_list() == [1, 2, 3]
    assert parquet["loss_q"].to_list() == [None, 0.5, None]
    assert parquet["alpha"][1] == pytest.approx(0.01)
    assert parquet["note"].to_list() == [None, None, "eval"]
    assert csv.columns == parquet.columns and csv["env_steps"].to_list() == [4800, 9600, 14400]
    # reopening (resume) restores the rows without the null padding
    assert MetricsLog(tmp_path).rows == log.rows
    assert log.rows[0] == {"epoch": 1, "env_steps": 4800}


def test_metrics_int_and_float_in_one_column_become_float(tmp_path):
    log = MetricsLog(tmp_path)
    log.append({"epoch": 1, "x": 1})
    log.append({"epoch": 2, "x": 2.5})
    assert pl.read_parquet(log.parquet_path)["x"].to_list() == [1.0, 2.5]


def test_metrics_rejects_bad_rows(tmp_path):
    log = MetricsLog(tmp_path)
    with pytest.raises(ValueError, match="epoch"):
        log.append({"loss": 1.0})
    with pytest.raises(TypeError, match="scalar"):
        log.append({"epoch": 1, "v": np.zeros(3)})
    with pytest.raises(TypeError, match="must be an int"):
        log.append({"epoch": 1.5})
    with pytest.raises(ValueError, match="from 1"):
        log.append({"epoch": 0})
    log.append({"epoch": 3})
    with pytest.raises(ValueError, match="not after"):
        log.append({"epoch": 3})


def test_metrics_rewrite_is_atomic(tmp_path, monkeypatch):
    log = MetricsLog(tmp_path)
    log.append({"epoch": 1, "a": 1.0})
    before = (tmp_path / "metrics.parquet").read_bytes()

    def broken_write_parquet(self, file, *a, **k):
        file.write(b"PAR1 half")
        raise OSError("disk full")

    monkeypatch.setattr(pl.DataFrame, "write_parquet", broken_write_parquet)
    with pytest.raises(OSError):
        log.append({"epoch": 2, "a": 2.0})
    assert (tmp_path / "metrics.parquet").read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["metrics.csv", "metrics.csv.sha256", "metrics.parquet", "metrics.parquet.sha256"]


def test_truncate_after(tmp_path):
    log = MetricsLog(tmp_path)
    for e in range(1, 7):
        log.append({"epoch": e, "v": float(e)})
    assert log.truncate_after(3) == 3
    assert pl.read_parquet(log.parquet_path)["epoch"].to_list() == [1, 2, 3]
    assert pl.read_csv(log.csv_path)["epoch"].to_list() == [1, 2, 3]
    reopened = MetricsLog(tmp_path)
    assert reopened.last_epoch() == 3
    reopened.append({"epoch": 4, "v": 40.0})
    assert runlog.read_metrics(tmp_path)["v"].to_list() == [1.0, 2.0, 3.0, 40.0]
    assert reopened.truncate_after(10) == 0


def test_corrupt_metrics_file_is_reported(tmp_path):
    (tmp_path / "metrics.parquet").write_bytes(b"garbage")
    with pytest.raises(RunDirError, match="metrics.parquet"):
        MetricsLog(tmp_path)


def test_run_dir_metrics_log(tmp_path):
    run = RunDir.create(make_cfg(tmp_path), now=NOW)
    run.metrics().append({"epoch": 1})
    assert run.metrics().rows == [{"epoch": 1}]


def test_metrics_written_before_the_convention_read_counted_from_one(tmp_path):
    """A file that counted epochs from 0 (its first row says 0) reads shifted by one everywhere: MetricsLog (resume,
    the library), read_metrics (pictures, sweeps) and rsd analyze; a file that counts from 1 reads as written."""
    from rsd.analysis.load import _scan_metrics

    for first, expected in ((0, [1, 2, 3]), (1, [1, 2, 3])):
        folder = tmp_path / f"first{first}"
        folder.mkdir()
        frame = pl.DataFrame({"epoch": list(range(first, first + 3)), "env_steps": [800, 1600, 2400]})
        runlog.write_parquet_checked(folder / "metrics.parquet", frame)
        runlog.write_csv_checked(folder / "metrics.csv", frame)
        assert [r["epoch"] for r in MetricsLog(folder).rows] == expected
        assert runlog.read_metrics(folder)["epoch"].to_list() == expected
        assert _scan_metrics(folder / "metrics.parquet", None).collect()["epoch"].to_list() == expected


# ---------------------------------------------------------------- tensorboard


def test_tensorboard_reason_matches_importability():
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401

        importable = True
    except Exception:
        importable = False
    reason = runlog.tensorboard_unavailable_reason()
    assert (reason is None) == importable
    if not importable:
        assert "--tensorboard" in reason and "tensorboard" in reason
        with pytest.raises(RunDirError, match="--tensorboard"):
            runlog.TensorBoardLog("unused")


# ---------------------------------------------------------------- progress


def test_progress_reports_rates_and_cover():
    t = [100.0]
    buf = io.StringIO()
    p = Progress(total_env_steps=48000, initial_env_steps=4800, initial_grad_steps=150, file=buf, disable=False,
                 clock=lambda: t[0])
    t[0] = 102.0
    p.update(env_steps=14400, epoch=2, grad_steps=450, cover=17)
    env_rate, grad_rate = p.rates()
    assert env_rate == pytest.approx(4800.0) and grad_rate == pytest.approx(150.0)
    assert p.postfix() == {"epoch": "2", "env/s": "4800", "grad/s": "150.0", "cover": "17"}
    assert p.bar.n == 14400
    p.summary("epoch 2 | cover 17")
    p.close()
    text = buf.getvalue()
    assert "epoch 2 | cover 17" in text and "cover=17" in text


def test_format_summary():
    line = runlog.format_summary(50, 240000, {"cover": 31, "fd": 1.23456, "skip": None})
    assert line == "epoch 50 | 240,000 steps | cover 31 | fd 1.235"


def test_progress_prints_plain_lines_when_not_a_terminal():
    import io

    out = io.StringIO()  # not a tty: tqdm disables its bar
    progress = runlog.Progress(total_env_steps=9600, file=out)
    progress.line_every_s = 0.0
    progress.update(env_steps=4800, epoch=1, grad_steps=150, cover=12)
    progress.close()
    text = out.getvalue()
    assert "env steps 4,800/9,600" in text and "epoch 1" in text and "cover 12" in text
