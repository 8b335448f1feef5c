"""Tasks completed on the kitchen: the score's arithmetic, and a tiny discrete run of each method that writes
it into metrics.parquet and eval.parquet, resumes, and shows up in `rsd analyze`'s kitchen table."""

import dataclasses

import numpy as np
import polars as pl
import pytest

from rsd import analysis, cli
from rsd.envs.kitchen import TASKS
from rsd.evaluation.cover import Rollouts
from rsd.evaluation.kitchen import KitchenResult, evaluation_skills
from rsd.training.trainer import train
from tests._tiny_train import tiny_config


def result(done):
    done = np.asarray(done, dtype=bool)
    n = len(done)
    rollouts = Rollouts(skills=np.eye(n, dtype=np.float32), obs=np.zeros((n, 2, 39), np.float32),
                        xy=np.zeros((n, 2, 2)))
    return KitchenResult(rollouts=rollouts, done=done)


def test_a_task_counts_once_whichever_trajectory_completes_it():
    r = result([[1, 0, 0, 0, 0, 0, 1], [1, 1, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0, 0]])
    assert r.completed.tolist() == [True, True, False, False, False, False, True]
    assert (r.tasks, r.tasks_all) == (2, 3)  # the top burner is the seventh task, outside METRA's six
    metrics = r.metrics()
    assert metrics["eval_kitchen_tasks"] == 2.0 and metrics["eval_kitchen_tasks_all"] == 3.0
    assert [metrics[f"eval_kitchen_{t}"] for t in TASKS] == [1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]


def test_discrete_skills_are_each_rolled_out_once_continuous_from_the_prior():
    np.testing.assert_array_equal(evaluation_skills(5, True, None, 0), np.eye(5, dtype=np.float32))
    prior = lambda n, rng: rng.standard_normal((n, 3))  # noqa: E731
    assert evaluation_skills(3, False, prior, 0).shape == (48, 3)


@pytest.mark.parametrize("method", ["rsd", "metra", "diayn"])
def test_a_tiny_discrete_kitchen_run_records_tasks_and_resumes(tmp_path, method):
    cfg = dataclasses.replace(tiny_config(tmp_path, method, epochs=4), env="kitchen", skill_type="discrete",
                              skill_dim=6, eval_every=2, checkpoint_every=2)
    run = train(cfg)
    metrics = pl.read_parquet(run / "metrics.parquet")
    evaluated = metrics.filter(pl.col("eval_kitchen_tasks").is_not_null())
    assert evaluated["epoch"].to_list() == [2, 4]  # the evaluations after epochs 2 and 4, as eval.parquet says
    assert {f"eval_kitchen_{t}" for t in TASKS} <= set(metrics.columns)
    assert ((evaluated["eval_kitchen_tasks"] <= evaluated["eval_kitchen_tasks_all"])
            & (evaluated["eval_kitchen_tasks_all"] <= 7)).all()
    rows = pl.read_parquet(run / "eval.parquet").filter(pl.col("task") == "kitchen")
    assert rows.height == 2 * 6  # every one-hot skill, at each of the two evaluations
    assert all(sum(s) == 1.0 for s in rows["skill"].to_list())
    if method == "rsd":
        assert metrics["stage_boundary"].sum() >= 1  # the discrete generator's stages ran
    longer = dataclasses.replace(cfg, total_env_steps=cfg.total_env_steps + 2 * 200)
    train(longer, resume_dir=run)
    assert pl.read_parquet(run / "metrics.parquet").height == 6


def test_analyze_shows_the_kitchen_table_for_kitchen_runs(tmp_path, capsys):
    cfg = dataclasses.replace(tiny_config(tmp_path, "metra", epochs=2), env="kitchen", skill_type="discrete",
                              skill_dim=4, eval_every=2, checkpoint_every=2)
    train(cfg)
    table = analysis.kitchen_tasks_table(analysis.load_runs([tmp_path / "runs"]), [400])
    assert table.select("steps", "env", "method", "n_seeds").rows() == [(400, "kitchen", "metra", 1)]
    assert cli.main(["analyze", str(tmp_path / "runs")]) == 0
    out = capsys.readouterr().out
    assert "Kitchen: tasks completed" in out and "tasks (of 6)" in out


def test_the_kitchen_table_reads_what_rsd_eval_writes(tmp_path, capsys):
    """`rsd eval` writes kitchen rows into eval.parquet only (no metrics row): the table must show them, with the
    score the evaluation itself reported (tasks any trajectory completed; METRA's six, and all seven)."""
    cfg = dataclasses.replace(tiny_config(tmp_path, "metra", epochs=2), env="kitchen", skill_type="discrete",
                              skill_dim=4, eval_every=2, checkpoint_every=2)
    run = train(cfg)
    trained = pl.read_parquet(run / "metrics.parquet").filter(pl.col("eval_kitchen_tasks").is_not_null())
    table = analysis.kitchen_tasks_table(analysis.load_runs([run]))
    assert table["tasks_mean"].to_list() == trained["eval_kitchen_tasks"].to_list()  # the same evaluation, both ways
    assert table["tasks_all_mean"].to_list() == trained["eval_kitchen_tasks_all"].to_list()
    bare = train(dataclasses.replace(cfg, eval_every=0, out=str(tmp_path / "bare")))
    assert analysis.kitchen_tasks_table(analysis.load_runs([bare])).height == 0
    assert cli.main(["eval", str(bare)]) == 0
    capsys.readouterr()
    rows = pl.read_parquet(bare / "eval.parquet").filter(pl.col("task") == "kitchen")
    done = {t for tasks in rows["kitchen_tasks"].to_list() for t in tasks}
    table = analysis.kitchen_tasks_table(analysis.load_runs([bare]))
    assert table.select("env", "method", "n_seeds").rows() == [("kitchen", "metra", 1)]
    assert table["tasks_all_mean"].to_list() == [float(len(done))]
    assert table["tasks_mean"].to_list() == [float(len(done - {"top_burner"}))]


def synthetic_kitchen_runs(done_by_run):
    """Runs whose one kitchen evaluation (at 400 steps) completed the given tasks: {(method, seed): [tasks]}."""
    from rsd.analysis.load import RUN_KEY, Runs

    names = [f"kitchen__{m}__{s}" for m, s in done_by_run]
    runs = pl.DataFrame({RUN_KEY: names, "run": names, "env": ["kitchen"] * len(names),
                         "method": [m for m, _ in done_by_run], "seed": [s for _, s in done_by_run],
                         "last_env_steps": [400] * len(names), "complete": [True] * len(names)})
    evals = pl.DataFrame({RUN_KEY: names, "task": ["kitchen"] * len(names), "env_steps": [400] * len(names),
                          "kitchen_tasks": list(done_by_run.values())},
                         schema={RUN_KEY: pl.String, "task": pl.String, "env_steps": pl.Int64,
                                 "kitchen_tasks": pl.List(pl.String)})
    return Runs(runs=runs, metrics=pl.DataFrame({RUN_KEY: names}), evals=evals)


def test_the_kitchen_table_gives_each_tasks_rate_and_the_paired_difference():
    runs = synthetic_kitchen_runs({
        ("rsd", 0): ["kettle", "microwave"], ("rsd", 1): ["kettle"], ("rsd", 2): ["kettle", "top_burner"],
        ("metra", 0): ["microwave"], ("metra", 1): [], ("metra", 2): ["kettle"],
    })
    table = analysis.kitchen_tasks_table(runs, [400]).sort("method")
    metra, rsd = table.rows(named=True)
    assert (rsd["tasks_mean"], metra["tasks_mean"]) == (4 / 3, 2 / 3)  # the top burner is not one of METRA's six
    assert (rsd["rate_kettle"], rsd["rate_microwave"], rsd["rate_top_burner"]) == (1.0, 1 / 3, 1 / 3)
    assert (metra["rate_kettle"], metra["rate_microwave"], metra["rate_light_switch"]) == (1 / 3, 1 / 3, 0.0)
    paired = analysis.paired_at_steps(runs, [400], score="kitchen")
    (row,) = paired.rows(named=True)
    assert (row["a"], row["b"], row["n_pairs"]) == ("metra", "rsd", 3)
    assert row["mean_diff"] == pytest.approx(-2 / 3)  # per seed: 1-2, 0-1, 1-1
    assert (row["wins"], row["losses"]) == (0, 2) and row["ci_low"] <= row["mean_diff"] <= row["ci_high"]
    with pytest.raises(analysis.AnalysisError, match="unknown score"):
        analysis.paired_at_steps(runs, [400], score="tasks")


def test_rsd_analyze_prints_the_kitchen_rates_and_the_paired_table(tmp_path, capsys):
    cfgs = [dataclasses.replace(tiny_config(tmp_path, method, epochs=2), env="kitchen", skill_type="discrete",
                                skill_dim=4, eval_every=2, checkpoint_every=2) for method in ("metra", "rsd")]
    for cfg in cfgs:
        train(cfg)
    assert cli.main(["analyze", str(tmp_path / "runs"), "--at-steps", "400", "--table", "kitchen"]) == 0
    out = capsys.readouterr().out
    assert "kettle" in out and "light switch" in out  # one rate column per task
    assert "groups compared seed by seed" in out and "metra" in out and "rsd" in out
