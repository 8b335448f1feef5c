"""rsd.analysis.load_runs: finding run folders, tolerating runs in progress, skipping broken ones."""

import json

import polars as pl
import pytest
from _analysis_runs import cover_evals, write_config, write_run

from rsd import analysis
from rsd.storage.results import cover_column
from rsd.storage.runfiles import sidecar, write_parquet_checked


def reasons(runs):
    return {s.path: s.reason for s in runs.skipped}


def test_one_run_folder_loads_with_identity_columns(tmp_path):
    folder = write_run(tmp_path, "antmaze-large", "metra", 4, covers={1: 10.0, 3: 12.0}, epochs=5)
    runs = analysis.load_runs([folder])
    assert len(runs) == 1 and runs.skipped == []
    m = runs.metrics
    assert m.height == 5
    assert m.columns[:6] == ["path", "run", "env", "method", "seed", "preset"]
    assert m["env"].unique().to_list() == ["antmaze-large"]
    assert m["method"].unique().to_list() == ["metra"]
    assert m["seed"].unique().to_list() == [4]
    assert m["preset"].unique().to_list() == ["cpu"]
    assert m["run"].unique().to_list() == [folder.name]
    assert m["env_steps"].to_list() == [1000, 2000, 3000, 4000, 5000]
    assert m["loss_phi"].null_count() == 0  # every column is loaded by default
    row = runs.runs.row(0, named=True)
    assert row["epochs"] == 5 and row["last_env_steps"] == 5000 and row["complete"] is True
    assert row["has_eval"] is False
    assert row["total_env_steps"] == 5000 and row["batch_size"] == 256  # config fields come along


def test_a_folder_of_run_folders_counts_as_all_of_them_at_any_depth(tmp_path):
    write_run(tmp_path / "runs" / "exp1", method="rsd", covers={0: 1.0})
    write_run(tmp_path / "runs" / "exp1", method="metra", covers={0: 2.0})
    write_run(tmp_path / "runs" / "exp2" / "deeper", method="lsd", covers={0: 3.0})
    runs = analysis.load_runs([tmp_path / "runs"])
    assert sorted(runs.runs["method"].to_list()) == ["lsd", "metra", "rsd"]
    assert runs.skipped == []


def test_globs_are_expanded_and_each_run_counts_once(tmp_path):
    a = write_run(tmp_path, method="rsd", covers={0: 1.0})
    write_run(tmp_path, method="metra", covers={0: 2.0})
    runs = analysis.load_runs([str(tmp_path / "*__rsd__*"), a, tmp_path])
    assert sorted(runs.runs["method"].to_list()) == ["metra", "rsd"]
    none = analysis.load_runs([str(tmp_path / "*__dads__*")])
    assert len(none) == 0
    assert "no file or folder matches" in none.skipped[0].reason


def test_only_the_needed_columns_when_asked(tmp_path):
    folder = write_run(tmp_path, covers={0: 1.0})
    runs = analysis.load_runs([folder], columns=["loss_q", "not_a_column"])
    assert set(runs.metrics.columns) == {"path", "run", "env", "method", "seed", "preset", "epoch", "env_steps",
                                         "wall_time", cover_column("authors"), "loss_q"}


def test_runs_with_different_metric_columns_stack(tmp_path):
    write_run(tmp_path, method="rsd", covers={0: 1.0})  # has regret_mean …
    write_run(tmp_path, method="metra", covers={0: 2.0}, column="eval_cover_coords")  # legacy column
    runs = analysis.load_runs([tmp_path])
    assert runs.metrics.height == 2
    assert runs.metrics.filter(pl.col("method") == "metra")["regret_mean"].to_list() == [None]


def test_a_run_in_progress_loads_what_it_has(tmp_path):
    folder = write_run(tmp_path, covers={1: 5.0}, epochs=3, total_epochs=10)
    runs = analysis.load_runs([tmp_path])
    row = runs.runs.row(0, named=True)
    assert row["complete"] is False and row["last_env_steps"] == 3000 and row["total_env_steps"] == 10_000
    assert str(folder) in runs.runs["path"].to_list()


def test_broken_and_unfinished_folders_are_skipped_with_the_reason(tmp_path):
    good = write_run(tmp_path, method="rsd", covers={0: 1.0})
    corrupt = write_run(tmp_path, method="metra", covers={0: 1.0})
    (corrupt / "metrics.parquet").write_bytes(b"PAR1 this is not parquet")
    legacy = write_run(tmp_path, method="metra", seed=4, covers={0: 1.0})  # written before checksums existed
    sidecar(legacy / "metrics.parquet").unlink()
    (legacy / "metrics.parquet").write_bytes(b"PAR1 this is not parquet")
    no_config = write_run(tmp_path, method="lsd", covers={0: 1.0})
    (no_config / "config.json").unlink()
    bad_json = write_run(tmp_path, method="diayn", covers={0: 1.0})
    (bad_json / "config.json").write_text("{ not json")
    no_env = write_run(tmp_path, method="dads", covers={0: 1.0})
    data = json.loads((no_env / "config.json").read_text())
    del data["config"]["env"]
    (no_env / "config.json").write_text(json.dumps(data))
    starting = tmp_path / "pointmaze-large__rsd__7__20260101-120000"  # mkdir done, config.json not yet
    starting.mkdir()
    no_metrics = tmp_path / "pointmaze-large__rsd__8__20260101-120000"  # config written, first epoch not done
    no_metrics.mkdir()
    write_config(no_metrics, "pointmaze-large", "rsd", 8)
    string_steps = write_run(tmp_path, method="rsd", seed=9, covers={0: 1.0})
    write_parquet_checked(string_steps / "metrics.parquet", pl.DataFrame({"epoch": [0], "env_steps": ["lots"]}))

    runs = analysis.load_runs([tmp_path])
    assert runs.runs["path"].to_list() == [str(good)]
    why = reasons(runs)
    assert "metrics.parquet: corrupt" in why[str(corrupt)]
    assert "metrics.parquet: unreadable" in why[str(legacy)]
    assert "no config.json" in why[str(no_config)]
    assert "config.json: unreadable" in why[str(bad_json)]
    assert "config.env is missing" in why[str(no_env)]
    assert "no config.json yet" in why[str(starting)]
    assert "no metrics.parquet yet" in why[str(no_metrics)]
    assert "'env_steps' is not numeric" in why[str(string_steps)]
    assert len(runs.skipped) == 8


def test_a_broken_eval_parquet_drops_only_that_file(tmp_path):
    folder = write_run(tmp_path, covers={0: 1.0}, evals=cover_evals({(1, "authors"): [[(0, 0)]]}))
    other = write_run(tmp_path, method="metra", covers={0: 2.0}, evals=cover_evals({(1, "authors"): [[(0, 0)]]}))
    (folder / "eval.parquet").write_bytes(b"garbage")  # written by hand: no checksum beside it
    runs = analysis.load_runs([tmp_path])
    assert len(runs) == 2  # the metrics of both runs stay
    assert runs.evals["path"].unique().to_list() == [str(other)]
    assert "unreadable" in reasons(runs)[str(folder / "eval.parquet")]
    assert runs.runs.filter(pl.col("path") == str(folder))["has_eval"].to_list() == [False]


def test_eval_rows_take_their_identity_from_config_json(tmp_path):
    evals = cover_evals({(1, "authors"): [[(0, 0)]]}, env="ant", method="dads", seed=99)
    folder = write_run(tmp_path, "pointmaze-large", "rsd", 2, covers={0: 1.0}, evals=evals)
    runs = analysis.load_runs([folder])
    row = runs.evals.row(0, named=True)
    assert (row["env"], row["method"], row["seed"], row["preset"], row["run"]) == (
        "pointmaze-large", "rsd", 2, "cpu", folder.name)


@pytest.mark.parametrize("make", ["missing", "file", "empty-dir"])
def test_paths_without_run_folders_are_reported(tmp_path, make):
    target = tmp_path / "x"
    if make == "file":
        target.write_text("hello")
    elif make == "empty-dir":
        (target / "sub").mkdir(parents=True)
    runs = analysis.load_runs([target])
    assert len(runs) == 0
    assert runs.skipped[0].path == str(target)
    assert {"missing": "does not exist", "file": "not a folder", "empty-dir": "no run folders"}[make] in str(
        runs.skipped[0])


def test_nothing_loaded_gives_empty_frames_with_the_key_columns(tmp_path):
    runs = analysis.load_runs([tmp_path])
    assert len(runs) == 0
    assert {"path", "env", "method", "seed"} <= set(runs.runs.columns)
    assert {"path", "env_steps"} <= set(runs.metrics.columns)
    assert not runs.has_evals
