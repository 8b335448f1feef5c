"""benches/python/repr_rank.py reads a run's checkpoints and prints ψ's rank over the maze, a number in [1, d]
that follows the representation: a φ that maps every state onto one line reads as 1."""

import math

from _bench_scripts import run_bench, table_rows
from _tiny_train import tiny_config

from rsd.training.trainer import train


def test_ranks_of_a_tiny_run_are_between_one_and_the_skill_dimension(tmp_path):
    run = train(tiny_config(tmp_path, "metra", epochs=4, checkpoint_every=2))
    result = run_bench("repr_rank.py", str(run), "--epochs", "2", "4")
    assert result.returncode == 0, result.stderr
    (row,) = table_rows(result.stdout, run.name)
    ranks = [float(c) for c in row[1:]]
    assert len(ranks) == 2 and all(1.0 - 1e-9 <= r <= 2.0 + 1e-9 and math.isfinite(r) for r in ranks), ranks


def test_a_missing_checkpoint_is_an_error_not_a_number(tmp_path):
    run = train(tiny_config(tmp_path, "metra", epochs=2, checkpoint_every=2))
    result = run_bench("repr_rank.py", str(run), "--epochs", "7")
    assert result.returncode == 2 and "repr_rank:" in result.stderr and "Traceback" not in result.stderr
