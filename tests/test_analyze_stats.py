"""rsd.analysis statistics on synthetic run folders, checked against hand-computed means and sample stds."""

import math

import numpy as np
import polars as pl
import pytest
from _analysis_runs import both, cover_evals, goal_evals, write_run

from rsd import analysis
from rsd.analysis.stats import bootstrap_mean_ci
from rsd.storage.results import cover_column
from rsd.storage.runfiles import write_parquet_checked

# Evaluations at epochs 1, 3, 5 → env steps 2000, 4000, 6000.
RSD_COVERS = {0: {1: 2.0, 3: 4.0, 5: 6.0}, 1: {1: 4.0, 3: 6.0, 5: 8.0}, 2: {1: 3.0, 3: 5.0, 5: 10.0}}


@pytest.fixture
def three_seeds(tmp_path):
    """rsd × 3 seeds with RSD_COVERS; metra × 1 seed (5, 7, 9); a second env with one lsd run."""
    for seed, covers in RSD_COVERS.items():
        write_run(tmp_path, method="rsd", seed=seed, covers=covers)
    write_run(tmp_path, method="metra", seed=0, covers={1: 5.0, 3: 7.0, 5: 9.0})
    write_run(tmp_path, "antmaze-medium", "lsd", 0, covers={1: 1.0})
    return analysis.load_runs([tmp_path])


def rows(frame, **where):
    for key, value in where.items():
        frame = frame.filter(pl.col(key) == value)
    return frame.to_dicts()


def test_curves_mean_and_sample_std_over_seeds(three_seeds):
    curves = analysis.coverage_curves(three_seeds)
    rsd = rows(curves, method="rsd")
    assert [r["env_steps"] for r in rsd] == [2000, 4000, 6000]
    assert [r["mean"] for r in rsd] == pytest.approx([3.0, 5.0, 8.0])
    assert [r["std"] for r in rsd] == pytest.approx([1.0, 1.0, 2.0])  # ddof=1: sqrt(((−2)²+0+2²)/2) = 2
    assert [r["n_seeds"] for r in rsd] == [3, 3, 3]
    assert np.std([6.0, 8.0, 10.0], ddof=1) == pytest.approx(rsd[2]["std"])


def test_one_seed_has_a_null_std_not_zero(three_seeds):
    metra = rows(analysis.coverage_curves(three_seeds), method="metra")
    assert [r["mean"] for r in metra] == [5.0, 7.0, 9.0]
    assert all(r["std"] is None and r["n_seeds"] == 1 for r in metra)


def test_groups_by_any_key(three_seeds):
    by_env = analysis.coverage_curves(three_seeds, by=("env",))
    maze = rows(by_env, env="pointmaze-large", env_steps=2000)[0]
    assert maze["mean"] == pytest.approx((2 + 4 + 3 + 5) / 4) and maze["n_seeds"] == 4
    assert maze["std"] == pytest.approx(np.std([2, 4, 3, 5], ddof=1))
    per_seed = analysis.coverage_curves(three_seeds, by=("method", "seed"))
    assert rows(per_seed, method="rsd", seed=2, env_steps=6000)[0]["mean"] == 10.0


def test_config_fields_group_from_the_config_not_from_same_named_metrics(tmp_path):
    # metrics.parquet has a buffer_size column (fill level, 1000·(epoch+1)); --by buffer_size means the config field.
    write_run(tmp_path, seed=0, covers={0: 2.0}, buffer_size=5_000)
    write_run(tmp_path, seed=1, covers={0: 4.0}, buffer_size=5_000)
    write_run(tmp_path, seed=2, covers={0: 9.0}, buffer_size=7_000, kl_mode="mc")
    runs = analysis.load_runs([tmp_path])
    table = analysis.final_cover(runs, by=("buffer_size",))
    assert table.select("buffer_size", "mean", "n_seeds").rows() == [(5000, 3.0, 2), (7000, 9.0, 1)]
    assert analysis.final_cover(runs, by=("kl_mode",))["kl_mode"].to_list() == ["authors", "mc"]


def test_exact_alignment_averages_only_runs_evaluated_at_that_step(tmp_path):
    # A is evaluated at 1000, 2000, 3000; B (twice the steps per epoch) at 2000 (epoch 0) and 6000 (epoch 2).
    write_run(tmp_path, seed=0, covers={0: 1.0, 1: 2.0, 2: 3.0})
    write_run(tmp_path, seed=1, covers={0: 10.0, 2: 30.0}, steps_per_epoch=2000)
    runs = analysis.load_runs([tmp_path])
    curve = analysis.coverage_curves(runs, by=("method",)).select("env_steps", "mean", "n_seeds").rows()
    assert curve == [(1000, 1.0, 1), (2000, 6.0, 2), (3000, 3.0, 1), (6000, 30.0, 1)]


def test_carry_alignment_uses_the_last_evaluation_up_to_the_steps_trained(tmp_path):
    write_run(tmp_path, seed=0, covers={0: 1.0, 1: 2.0, 2: 3.0})  # trained to 3000
    write_run(tmp_path, seed=1, covers={0: 10.0, 2: 30.0}, steps_per_epoch=2000)  # trained to 6000
    runs = analysis.load_runs([tmp_path])
    curve = analysis.coverage_curves(runs, by=("method",), align="carry")
    # 1000: A only (B has no evaluation yet); 2000: A 2, B 10; 3000: A 3, B 10 (carried); 6000: B only (A stopped).
    assert curve.select("env_steps", "mean", "n_seeds").rows() == [
        (1000, 1.0, 1), (2000, 6.0, 2), (3000, 6.5, 2), (6000, 30.0, 1)]
    assert rows(curve, env_steps=3000)[0]["std"] == pytest.approx(np.std([3.0, 10.0], ddof=1))
    with pytest.raises(analysis.AnalysisError, match="unknown alignment"):
        analysis.coverage_curves(runs, align="nearest")


def test_cover_at_steps_takes_the_last_evaluation_at_or_before_n(three_seeds):
    table = analysis.cover_at_steps(three_seeds, [3500, 4000, 6000.0])
    at_3500 = rows(table, method="rsd", steps=3500)[0]
    assert at_3500["mean"] == pytest.approx(3.0) and at_3500["std"] == pytest.approx(1.0)  # the 2000-step values
    assert (at_3500["eval_steps_min"], at_3500["eval_steps_max"]) == (2000, 2000)
    assert rows(table, method="rsd", steps=4000)[0]["mean"] == pytest.approx(5.0)
    assert rows(table, method="rsd", steps=6000)[0]["std"] == pytest.approx(2.0)
    # The antmaze run trained only 2000 steps: no value at 3500, shown as n_seeds 0 rather than dropped.
    lsd = rows(table, method="lsd")
    assert [(r["steps"], r["n_seeds"], r["mean"]) for r in lsd] == [(3500, 0, None), (4000, 0, None), (6000, 0, None)]


def test_cover_at_steps_leaves_out_runs_that_have_not_reached_n(tmp_path):
    write_run(tmp_path, seed=0, covers={1: 4.0, 3: 8.0})  # finished at 4000
    write_run(tmp_path, seed=1, covers={1: 6.0}, epochs=3, total_epochs=4)  # in progress at 3000
    runs = analysis.load_runs([tmp_path])
    table = analysis.cover_at_steps(runs, [2000, 4000])
    assert table.select("steps", "mean", "n_seeds").rows() == [(2000, 5.0, 2), (4000, 8.0, 1)]
    final = analysis.final_cover(runs)  # the latest evaluation of each run, in progress or not
    assert final.select("mean", "n_seeds", "eval_steps_min", "eval_steps_max").rows() == [(7.0, 2, 2000, 4000)]


def test_cover_at_steps_rejects_fractional_steps(three_seeds):
    with pytest.raises(analysis.AnalysisError, match="whole number"):
        analysis.cover_at_steps(three_seeds, [1.5])


def test_new_cover_column_wins_over_the_legacy_one_and_metra_has_its_own(tmp_path):
    folder = write_run(tmp_path, covers={0: 3.0})
    frame = pl.read_parquet(folder / "metrics.parquet").with_columns(
        pl.lit(99.0).alias("eval_cover_coords"), pl.lit(7.0).alias(cover_column("metra")))
    write_parquet_checked(folder / "metrics.parquet", frame)
    write_run(tmp_path, seed=1, covers={0: 5.0}, column="eval_cover_coords")  # legacy only
    runs = analysis.load_runs([tmp_path])
    assert analysis.final_cover(runs)["mean"].to_list() == [4.0]  # (3 + 5) / 2, not 99
    metra = analysis.final_cover(runs, protocol="metra")
    assert metra.select("mean", "n_seeds").rows() == [(7.0, 1)]
    with pytest.raises(analysis.AnalysisError, match="unknown CoverCoords protocol"):
        analysis.final_cover(runs, protocol="lsd")


def test_unknown_grouping_key_is_an_error(three_seeds):
    with pytest.raises(analysis.AnalysisError, match="cannot group by colour"):
        analysis.coverage_curves(three_seeds, by=("env", "colour"))
    with pytest.raises(analysis.AnalysisError, match="at least one key"):
        analysis.coverage_curves(three_seeds, by=())


def test_zero_shot_table_fd_and_ar_from_the_latest_evaluation(tmp_path):
    # Per run FD = mean distance and AR = mean success of its latest epoch; then mean ± sample std over seeds.
    per_seed = {
        0: [(1.0, True), (3.0, False)],  # FD 2, AR 0.5
        1: [(2.0, True), (2.0, True)],  # FD 2, AR 1
        2: [(5.0, False), (7.0, False)],  # FD 6, AR 0
    }
    for seed, goals in per_seed.items():
        evals = goal_evals({(2, "rsd", "early-stop"): goals,
                            (1, "rsd", "early-stop"): [(100.0, False)] * 2,  # older epoch: ignored
                            (2, "rsd", "final-distance"): [(1.0, False), (1.0, False)]}, seed=seed)
        write_run(tmp_path, seed=seed, covers={0: 1.0}, epochs=3, evals=evals)
    runs = analysis.load_runs([tmp_path])
    table = analysis.zero_shot_table(runs)
    early = rows(table, success_rule="early-stop")[0]
    assert early["fd_mean"] == pytest.approx(10 / 3)
    assert early["fd_std"] == pytest.approx(np.std([2, 2, 6], ddof=1))
    assert early["ar_mean"] == pytest.approx(0.5)
    assert early["ar_std"] == pytest.approx(0.5)  # std of (0.5, 1, 0), ddof=1
    assert (early["n_seeds"], early["goals"], early["eval_steps_min"], early["eval_steps_max"]) == (3, 2, 2000, 2000)
    final = rows(table, success_rule="final-distance")[0]
    assert (final["fd_mean"], final["fd_std"], final["ar_mean"]) == (1.0, 0.0, 0.0)
    assert table["protocol"].to_list() == ["rsd", "rsd"]


def test_zero_shot_latest_epoch_is_per_protocol(tmp_path):
    evals = goal_evals({(4, "metra-f", "early-stop"): [(1.0, True)], (2, "metra-d", "early-stop"): [(3.0, False)],
                        (1, "metra-d", "early-stop"): [(9.0, True)]}, method="metra")
    write_run(tmp_path, method="metra", covers={0: 1.0}, epochs=5, evals=evals)
    table = analysis.zero_shot_table(analysis.load_runs([tmp_path]))
    assert table.select("protocol", "fd_mean", "ar_mean", "n_seeds").rows() == [
        ("metra-d", 3.0, 0.0, 1), ("metra-f", 1.0, 1.0, 1)]
    assert table["fd_std"].to_list() == [None, None]


def test_zero_shot_at_steps_takes_the_last_evaluation_at_or_before_n_of_runs_that_reached_n(tmp_path):
    # Evaluations at epochs 1 and 3 (env steps 1000, 3000). Seeds 0-1 trained 4 epochs, seed 2 only 2 of 4.
    per_seed = {0: ([(1.0, True), (1.0, False)], [(0.5, True), (0.5, True)]),  # AR 0.5 then 1
                1: ([(2.0, False), (2.0, False)], [(1.0, True), (3.0, False)]),  # AR 0 then 0.5
                2: ([(4.0, True), (4.0, True)], [(9.0, False), (9.0, False)])}  # AR 1 (then not reached)
    for seed, (early, late) in per_seed.items():
        evals = goal_evals({(1, "rsd", "early-stop"): early, (3, "rsd", "early-stop"): late}, seed=seed)
        if seed == 2:
            evals = evals.filter(pl.col("epoch") == 1)
        write_run(tmp_path, seed=seed, covers={0: 1.0}, epochs=4 if seed < 2 else 2, total_epochs=4, evals=evals)
    runs = analysis.load_runs([tmp_path])
    table = analysis.zero_shot_table(runs, steps=[2000, 4000, 5000])
    at_2k, at_4k = rows(table, steps=2000)[0], rows(table, steps=4000)[0]
    assert (at_2k["ar_mean"], at_2k["n_seeds"], at_2k["eval_steps_max"]) == (pytest.approx(0.5), 3, 1000)
    assert at_2k["fd_mean"] == pytest.approx((1 + 2 + 4) / 3)
    assert (at_4k["ar_mean"], at_4k["n_seeds"], at_4k["eval_steps_min"]) == (pytest.approx(0.75), 2, 3000)
    assert at_4k["ar_std"] == pytest.approx(np.std([1.0, 0.5], ddof=1))
    interval = bootstrap_mean_ci([0.5, 0.0, 1.0])
    assert (at_2k["ar_ci_low"], at_2k["ar_ci_high"]) == pytest.approx((interval.low, interval.high))
    assert rows(table, steps=5000) == []  # no run trained to 5000 steps
    latest = analysis.zero_shot_table(runs)
    assert latest["steps"].to_list() == [None] and latest["ar_mean"][0] == pytest.approx((1 + 0.5 + 1) / 3)


def test_paired_ar_pairs_each_group_and_protocol_within_a_success_rule(tmp_path):
    for seed, (rsd_ar, metra_d, metra_f) in enumerate([(1.0, 0.5, 0.0), (0.5, 0.5, 0.0), (1.0, 0.0, 0.5)]):
        def goals(ar):  # two goals per evaluation
            return [(1.0, True), (1.0, ar == 1.0)] if ar > 0 else [(1.0, False), (1.0, False)]
        write_run(tmp_path, method="rsd", seed=seed, covers={0: 1.0}, epochs=2, evals=goal_evals(
            {(1, "rsd", "early-stop"): goals(rsd_ar), (1, "rsd", "final-distance"): goals(0.0)}, seed=seed))
        write_run(tmp_path, method="metra", seed=seed, covers={0: 1.0}, epochs=2, evals=goal_evals(
            {(1, "metra-d", "early-stop"): goals(metra_d), (1, "metra-f", "early-stop"): goals(metra_f)},
            method="metra", seed=seed))
    table = analysis.paired_at_steps(analysis.load_runs([tmp_path]), [2000], score="ar")
    pairs = {(r["success_rule"], r["a"], r["b"]): r for r in table.to_dicts()}
    assert set(pairs) == {("early-stop", "metra, metra-d", "metra, metra-f"), ("early-stop", "metra, metra-d", "rsd, rsd"),
                          ("early-stop", "metra, metra-f", "rsd, rsd")}  # final-distance has one group: no pair
    d = pairs[("early-stop", "metra, metra-d", "rsd, rsd")]
    assert (d["n_pairs"], d["wins"], d["losses"]) == (3, 0, 2)
    assert d["mean_diff"] == pytest.approx(np.mean([0.5 - 1.0, 0.0, 0.0 - 1.0]))
    with pytest.raises(analysis.AnalysisError, match="unknown score"):
        analysis.paired_at_steps(analysis.load_runs([tmp_path]), [2000], score="fd")


def test_eval_cover_counts_distinct_cells_over_the_trajectories_of_an_evaluation(tmp_path):
    seed0 = cover_evals({(2, "authors"): [[(0, 0), (0, 1)], [(0, 1), (1, 1)], []],  # 3 cells
                         (1, "authors"): [[(5, 5)]],  # older: ignored
                         (2, "metra"): [[(0, 0)], [(0, 0)]]})  # 1 cell
    seed1 = cover_evals({(2, "authors"): [[(0, 0), (1, 0), (2, 0), (3, 0), (4, 0)]]}, seed=1)  # 5 cells
    goals = goal_evals({(2, "rsd", "early-stop"): [(1.0, True)]})  # goal rows are not cover rows
    write_run(tmp_path, seed=0, covers={0: 1.0}, epochs=3, evals=both(seed0, goals))
    write_run(tmp_path, seed=1, covers={0: 1.0}, epochs=3, evals=seed1)
    table = analysis.eval_cover_table(analysis.load_runs([tmp_path]))
    authors = rows(table, protocol="authors")[0]
    assert (authors["mean"], authors["n_seeds"]) == (4.0, 2)
    assert authors["std"] == pytest.approx(math.sqrt(2))
    assert authors["trajectories"] == pytest.approx(2.0)  # 3 and 1 trajectories
    metra = rows(table, protocol="metra")[0]
    assert (metra["mean"], metra["std"], metra["n_seeds"]) == (1.0, None, 1)


def test_eval_tables_are_empty_without_eval_parquet(three_seeds):
    assert analysis.zero_shot_table(three_seeds).height == 0
    assert analysis.eval_cover_table(three_seeds).height == 0


def test_runs_overview_shows_progress_and_latest_cover(tmp_path):
    write_run(tmp_path, seed=0, covers={1: 4.0, 3: 8.0})
    write_run(tmp_path, seed=1, covers={1: 6.0}, epochs=3, total_epochs=4)
    write_run(tmp_path, seed=2, epochs=1, total_epochs=4)  # no evaluation yet
    table = analysis.runs_overview(analysis.load_runs([tmp_path]))
    assert table.select("seed", "epochs", "last_env_steps", "complete", "last_cover").rows() == [
        (0, 4, 4000, True, 8.0), (1, 3, 3000, False, 6.0), (2, 1, 1000, False, None)]


def test_cover_table_gives_a_bootstrap_interval_of_the_mean(three_seeds):
    table = analysis.cover_at_steps(three_seeds, [6000])
    rsd = rows(table, method="rsd")[0]
    assert 6.0 <= rsd["ci_low"] < rsd["mean"] < rsd["ci_high"] <= 10.0
    metra = rows(table, method="metra")[0]
    assert metra["ci_low"] is None and metra["ci_high"] is None  # one seed: no interval


def test_paired_table_compares_groups_seed_by_seed(tmp_path):
    for seed, (a, b) in enumerate([(10.0, 7.0), (12.0, 8.0), (9.0, 9.5)]):
        write_run(tmp_path, method="rsd", seed=seed, covers={1: a})
        write_run(tmp_path, method="metra", seed=seed, covers={1: b})
    write_run(tmp_path, method="metra", seed=7, covers={1: 100.0})  # no rsd partner: not paired
    table = analysis.paired_at_steps(analysis.load_runs([tmp_path]), [2000])
    [row] = table.to_dicts()
    assert (row["a"], row["b"], row["n_pairs"]) == ("metra", "rsd", 3)
    assert row["mean_diff"] == pytest.approx(np.mean([7 - 10, 8 - 12, 9.5 - 9]))
    assert (row["wins"], row["losses"]) == (1, 2)
    assert row["p_value"] == pytest.approx(4 / 8)  # patterns with |mean| >= 2.17: ±(3, 4, ±0.5), 4 of 8


def test_paired_table_refuses_two_runs_of_one_seed_in_a_group(tmp_path):
    write_run(tmp_path, method="rsd", seed=0, covers={1: 1.0})
    write_run(tmp_path, method="rsd", seed=0, covers={1: 2.0}, name="pointmaze-large__rsd__0__20260101-000001")
    write_run(tmp_path, method="metra", seed=0, covers={1: 3.0})
    with pytest.raises(analysis.AnalysisError, match="one run per seed"):
        analysis.paired_at_steps(analysis.load_runs([tmp_path]), [2000])
