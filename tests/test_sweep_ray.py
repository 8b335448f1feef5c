"""`rsd sweep --backend ray`: two tiny trials on a local Ray instance land in the local backend's run-folder layout."""

from __future__ import annotations

import polars as pl
import pytest

from rsd import cli
from rsd.storage.runlog import RunDir
from tests.test_sweep_local import PER_EPOCH, TINY_SETS, run_folders

pytest.importorskip("ray.tune", reason="the Ray backend needs Ray Tune: pip install -e '.[ray]' (CI installs it)")


def test_two_trials_on_a_local_ray_instance(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a relative --out, as a user would write it: trials must still find it
    argv = ["sweep", "--env", "pointmaze-large", "--method", "rsd,metra", "--seeds", "0", "--backend", "ray",
            "--num-cpus", "2", "--cpus-per-trial", "1", "--steps", str(3 * PER_EPOCH), "--out", "runs",
            "--set", *TINY_SETS]
    code = cli.main(argv)
    text = capsys.readouterr().out
    assert code == 0, text
    assert text.count("] ok ") == 2 and "sweep: 2 ok" in text, text

    out = tmp_path / "runs"
    folders = run_folders(out)
    assert sorted(f.name.split("__")[1] for f in folders) == ["metra", "rsd"]
    for folder in folders:
        run = RunDir.open(folder)
        assert run.config.out == str(out) and run.config.torch_threads == 1
        assert pl.read_parquet(folder / "metrics.parquet")["epoch"].to_list() == [1, 2, 3]
        assert (folder / "train.log").read_text().startswith("rsd sweep: new run")
    assert list((out / ".ray").iterdir()), "Tune's experiment folder belongs under --out/.ray"

    # The resume rule is the local backend's: the same sweep again finds both runs finished.
    code = cli.main(argv)
    text = capsys.readouterr().out
    assert code == 0 and text.count("] skipped  ") == 2, text
    assert run_folders(out) == folders
