"""`rsd sweep --vectorize N` and `rsd train --seeds`: seeds of one configuration in one process, each in its own
run folder, resumed and skipped by a re-run like any sweep; bad flags are refused before anything is written."""

from __future__ import annotations

from pathlib import Path

import pytest

from rsd import cli, sweep
from rsd.storage.runlog import RunDir, read_metrics
from tests._tiny_train import tiny_config
from tests.test_sweep_local import PER_EPOCH, TINY_SETS, run_folders


def _sweep(capsys, out: Path, epochs: int, *extra: str) -> tuple[int, str]:
    code = cli.main(["sweep", "--env", "pointmaze-large", "--method", "rsd,metra", "--seeds", "0-2", "--jobs", "2",
                     "--vectorize", "2", "--steps", str(epochs * PER_EPOCH), "--out", str(out), "--set", *TINY_SETS,
                     "torch_threads=1", *extra])
    text, err = capsys.readouterr()
    return code, text + err


def test_group_seeds_groups_only_runs_that_differ_in_their_seed(tmp_path):
    runs = sweep.plan_sweep(["pointmaze-large"], ["rsd", "metra"], [0, 1, 2], out=str(tmp_path / "runs"))
    groups = sweep.group_seeds(runs, 2)
    assert [[r.label for r in g] for g in groups] == [
        ["pointmaze-large__rsd__0", "pointmaze-large__rsd__1"], ["pointmaze-large__rsd__2"],
        ["pointmaze-large__metra__0", "pointmaze-large__metra__1"], ["pointmaze-large__metra__2"]]
    assert [len(g) for g in sweep.group_seeds(runs, 1)] == [1] * 6


def test_a_vectorised_sweep_trains_resumes_and_skips(tmp_path, capsys):
    out = tmp_path / "runs"
    code, text = _sweep(capsys, out, 3)
    assert code == 0, text
    assert "6 runs in 4 processes of up to 2 seeds" in text and "sweep: 6 ok" in text
    folders = run_folders(out)
    assert sorted(RunDir.open(f).config.seed for f in folders) == [0, 0, 1, 1, 2, 2]
    for folder in folders:
        assert read_metrics(folder)["epoch"].to_list() == [1, 2, 3]
        assert (folder / "train.log").read_text().strip()
    together = [f for f in folders if "trained in one process with seeds 0, 1" in (f / "train.log").read_text()]
    assert len(together) == 2  # seed 1 of each method points at seed 0's log

    code, text = _sweep(capsys, out, 6)  # longer: every run resumes, again two seeds per process
    assert code == 0, text
    assert "sweep: 6 ok (6 resumed)" in text
    for folder in run_folders(out):
        assert read_metrics(folder)["epoch"].to_list() == list(range(1, 7))
    code, text = _sweep(capsys, out, 6)
    assert code == 0 and "6 skipped" in text


@pytest.mark.parametrize("command, extra, message", [
    ("sweep", ["--vectorize", "0"], "--vectorize must be between 1 and 64"),
    ("sweep", ["--vectorize", "65"], "--vectorize must be between 1 and 64"),
    ("sweep", ["--vectorize", "2", "--backend", "ray"], "--vectorize works with the local backend only"),
    ("train", ["--seeds", "0-1", "--seed", "3"], "--seeds trains new runs"),
    ("train", ["--seeds", "2-1"], "range '2-1' is empty"),
])
def test_bad_flags_are_refused_before_anything_is_written(tmp_path, capsys, command, extra, message):
    code = cli.main([command, "--env", "pointmaze-large", "--method", "rsd", "--out", str(tmp_path / "runs"), *extra])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_train_seeds_makes_one_folder_per_seed_and_resumes_them_together(tmp_path, capsys):
    out = tmp_path / "runs"
    base = ["train", "--env", "pointmaze-large", "--method", "metra", "--out", str(out), "--set", *TINY_SETS]
    assert cli.main([*base, "--seeds", "4,7", "--steps", str(3 * PER_EPOCH)]) == 0
    printed = capsys.readouterr().out
    folders = run_folders(out)
    assert sorted(RunDir.open(f).config.seed for f in folders) == [4, 7]
    assert all(f"run folder: {f}" in printed for f in folders)
    assert cli.main(["train", "--resume", *map(str, folders), "--steps", str(6 * PER_EPOCH)]) == 0
    for folder in folders:
        assert read_metrics(folder)["epoch"].to_list() == list(range(1, 7))


def test_resuming_runs_of_different_configurations_together_is_refused(tmp_path, capsys):
    a = tiny_config(tmp_path, "metra", epochs=1, seed=0)
    b = tiny_config(tmp_path, "metra", epochs=1, seed=1, batch_size=16)
    from rsd.training.trainer import train

    folders = [train(a), train(b)]
    code = cli.main(["train", "--resume", *map(str, folders)])
    assert code == 2
    assert "differs from seed 0 in batch_size" in capsys.readouterr().err
