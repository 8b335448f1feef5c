"""`rsd eval` on tiny trained checkpoints: both protocols, FD/AR in range, eval.parquet rows, pictures, bad input."""

from __future__ import annotations

import shutil

import polars as pl
import pytest

from rsd.cli import main
from rsd.storage.results import EVAL_FILE, POPULATION_FILE, eval_schema
from rsd.training.trainer import train
from tests._tiny_train import tiny_config


@pytest.fixture(scope="module")
def rsd_run(tmp_path_factory):
    return train(tiny_config(tmp_path_factory.mktemp("rsd"), "rsd", epochs=4, checkpoint_every=2))


@pytest.fixture(scope="module")
def metra_run(tmp_path_factory):
    return train(tiny_config(tmp_path_factory.mktemp("metra"), "metra", epochs=2, checkpoint_every=2))


def test_eval_writes_both_protocols_goals_and_pictures(rsd_run, capsys):
    assert main(["eval", str(rsd_run)]) == 0
    out = capsys.readouterr().out
    assert "epoch 4" in out and "(authors)" in out and "(metra)" in out and "rsd: FD" in out
    frame = pl.read_parquet(rsd_run / EVAL_FILE)
    assert frame.schema == pl.Schema(eval_schema())
    counts = dict(frame.group_by("protocol").len().iter_rows())
    assert counts == {"authors": 100, "metra": 48, "rsd": 46}
    goals = frame.filter(pl.col("task") == "goal")
    assert goals["final_distance"].min() >= 0 and goals["threshold"].unique().to_list() == [0.25]
    assert set(goals["success_rule"].unique()) == {"early-stop"}
    assert (frame["epoch"] == 4).all() and frame["env_steps"].unique().to_list() == [800]
    pictures = sorted(p.name for p in (rsd_run / "pictures").iterdir())
    assert "epoch_000004_trajectories_authors.png" in pictures and "epoch_000004_goals_rsd.png" in pictures
    assert "population.png" in pictures and "epoch_000004_population.png" in pictures
    assert all((rsd_run / "pictures" / p).stat().st_size > 5000 for p in pictures)
    population = pl.read_parquet(rsd_run / POPULATION_FILE)
    assert population["epoch"].unique().to_list() == [4] and population.height >= 1


def test_re_evaluating_replaces_the_same_evaluation(rsd_run):
    args = ["eval", str(rsd_run), "--protocol", "authors", "--no-goals", "--no-pictures", "--trajectories", "8"]
    assert main(args) == 0
    first = pl.read_parquet(rsd_run / EVAL_FILE)
    assert main(args) == 0
    again = pl.read_parquet(rsd_run / EVAL_FILE)
    assert again.height == first.height
    authors = again.filter((pl.col("protocol") == "authors") & (pl.col("epoch") == 4))
    assert authors.height == 8  # the 100 rows of the earlier authors evaluation were replaced


def test_other_checkpoint_and_final_distance_rule_add_rows(rsd_run):
    assert main(["eval", str(rsd_run), "--checkpoint", "2", "--no-pictures", "--trajectories", "4",
                 "--success-rule", "final-distance"]) == 0
    frame = pl.read_parquet(rsd_run / EVAL_FILE)
    assert set(frame["epoch"].unique()) >= {2, 4}
    rules = frame.filter(pl.col("task") == "goal").group_by("epoch", "success_rule").len()
    assert (2, "final-distance") in {(e, r) for e, r, _ in rules.iter_rows()}


def test_metra_has_fixed_and_dynamic_variants(metra_run):
    assert main(["eval", str(metra_run), "--no-pictures", "--trajectories", "4"]) == 0
    goals = pl.read_parquet(metra_run / EVAL_FILE).filter(pl.col("task") == "goal")
    assert set(goals["protocol"].unique()) == {"metra-d", "metra-f"}
    per_variant = goals.group_by("protocol").agg(pl.col("success").mean().alias("ar"))
    assert per_variant["ar"].is_between(0, 1).all()
    assert not (metra_run / POPULATION_FILE).exists()


@pytest.mark.parametrize("args, message", [
    (["--checkpoint", "9"], "no checkpoint at epoch 9 (available: 2, 4)"),
    (["--checkpoint", "last"], "epoch number or 'all'"),
    (["--trajectories", "0"], "--trajectories must be >= 1"),
    (["--device", "tpu"], "device must be cpu, cuda or cuda:N"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, rsd_run, capsys, args, message):
    run = tmp_path / rsd_run.name
    shutil.copytree(rsd_run, run, ignore=shutil.ignore_patterns(EVAL_FILE, POPULATION_FILE, "pictures"))
    assert main(["eval", str(run), *args]) == 2
    assert message in capsys.readouterr().err
    assert not (run / EVAL_FILE).exists() and not (run / "pictures").exists()


def test_missing_run_folder_exits_2(tmp_path, capsys):
    assert main(["eval", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_resume_redoes_the_evaluations_after_its_checkpoint(tmp_path):
    cfg = tiny_config(tmp_path, "rsd", epochs=4, checkpoint_every=2, eval_every=1)
    run = train(cfg)
    before = pl.read_parquet(run / EVAL_FILE).sort("epoch", "protocol", "index")
    assert before["epoch"].unique().to_list() == [1, 2, 3, 4]
    shutil.rmtree(run / "checkpoints" / "epoch_000004")
    train(cfg, resume_dir=run)
    after = pl.read_parquet(run / EVAL_FILE).sort("epoch", "protocol", "index")
    columns = [c for c in before.columns if c != "evaluated_at"]
    assert after.select(columns).equals(before.select(columns))


def test_training_evaluation_equals_rsd_eval_on_the_same_checkpoint(tmp_path, capsys):
    """One rule for the evaluation's random streams: the evaluation training runs after an epoch and `rsd eval`
    of the checkpoint written at that epoch give the same CoverCoords, trajectory for trajectory."""
    import polars as pl

    from rsd import cli
    from rsd.training.trainer import train
    from tests._tiny_train import tiny_config

    run = train(tiny_config(tmp_path, "rsd", epochs=4, checkpoint_every=2, eval_every=2))
    trained = pl.read_parquet(run / "eval.parquet").filter(pl.col("task") == "cover")
    assert cli.main(["eval", str(run), "--checkpoint", "4", "--protocol", "authors", "--no-goals",
                     "--no-pictures"]) == 0
    capsys.readouterr()
    again = pl.read_parquet(run / "eval.parquet").filter(pl.col("task") == "cover")
    cols = ["epoch", "protocol", "index", "cell_x", "cell_y", "final_x", "final_y"]
    at = pl.col("epoch") == 4
    assert again.filter(at).select(cols).sort("index").equals(trained.filter(at).select(cols).sort("index"))
    metrics = pl.read_parquet(run / "metrics.parquet")
    logged = metrics.filter(pl.col("eval_cover_coords_authors").is_not_null())["eval_cover_coords_authors"].to_list()
    cells = {(x, y) for xs, ys in zip(again.filter(at)["cell_x"], again.filter(at)["cell_y"]) for x, y in zip(xs, ys)}
    assert logged[-1] == len(cells)


def test_one_epoch_convention_across_metrics_evaluations_checkpoints_and_the_console(tmp_path, capsys):
    """An epoch is counted the same way everywhere: the number of epochs trained. After epoch k the metrics row,
    the evaluation rows (eval.parquet and the metrics' evaluation columns), the checkpoint folder and the console's
    evaluation line all say k; `rsd analyze` reads the same numbers (docs/cli.md, "Run folders")."""
    import polars as pl

    from rsd.analysis import load_runs
    from rsd.storage.checkpoint import list_checkpoints
    from rsd.training.trainer import train
    from tests._tiny_train import tiny_config

    run = train(tiny_config(tmp_path, "metra", epochs=4, checkpoint_every=2, eval_every=2))
    console = capsys.readouterr()
    out = console.out + console.err
    metrics = pl.read_parquet(run / "metrics.parquet")
    assert metrics["epoch"].to_list() == [1, 2, 3, 4]
    assert metrics["env_steps"].to_list() == [200, 400, 600, 800]  # the steps after each epoch (4 × 50 per epoch)
    evaluated = metrics.filter(pl.col("eval_cover_coords_authors").is_not_null())["epoch"].to_list()
    assert evaluated == [2, 4]
    assert sorted(pl.read_parquet(run / "eval.parquet")["epoch"].unique().to_list()) == [2, 4]
    assert [p.name for p in list_checkpoints(run)] == ["epoch_000002", "epoch_000004"]
    assert "last evaluation: epoch 4 (800 env steps)" in out, out
    assert load_runs([tmp_path]).metrics["epoch"].to_list() == [1, 2, 3, 4]
