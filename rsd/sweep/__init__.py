"""Sweeps: every combination of envs × methods × seeds, each trained by `rsd.training.trainer.train` in its own run folder.

    runs = plan_sweep(["pointmaze-large"], ["rsd", "metra"], [0, 1, 2], out="runs")
    for result in run_local(runs, jobs=2):
        print(result.line())

Planning validates every configuration before anything is written (a bad env, method or override is a
`ConfigError`). Executing a run (:func:`run_one`, shared by the local backend and `rsd.sweep.on_ray`) is
idempotent, which is what makes a re-run of the same sweep continue where the last one stopped:

* the run folders under ``out`` whose ``config.json`` has this run's config hash are its earlier attempts
  (the hash ignores `RESUME_MUTABLE_FIELDS` such as ``total_env_steps``, so a longer ``--steps`` still matches);
* one whose newest complete checkpoint reached ``epochs_for(cfg)`` → the run is finished and skipped;
* otherwise the attempt with the newest checkpoint is resumed (``train(cfg, resume_dir=...)``);
* no attempt → a new run folder.

Two sweeps that share a combination and run at the same time (or a sweep and a re-run of itself) would
otherwise both start a new folder or both resume the same one. :func:`run_one` therefore holds an exclusive
``flock`` on ``{out}/.sweep-locks/{hash}.lock`` while it decides and trains; the second process reports the
run as ``busy`` and leaves it alone. The kernel drops the lock when its process dies, so a killed sweep
leaves no stale lock. Where ``flock`` is unavailable (Windows) or does not work (some network filesystems)
this protection is absent; a plain ``rsd train`` of the same configuration never takes the lock.

Each run writes its stdout and stderr (progress lines, the trainer's messages, a traceback on failure) to
``{run_dir}/train.log``, so parallel runs do not interleave on the terminal; the sweep itself prints one
line per run as it ends (:meth:`RunResult.line`).
"""

from rsd.sweep.local import (
    describe_plan,
    group_seeds,
    run_local,
    split_finished,
    summary,
    threads_per_run,
    with_threads,
)
from rsd.sweep.plan import (
    FLAG_FIELDS,
    LOCK_DIR,
    LOG_FILE,
    MAX_RUNS,
    ExistingRun,
    SweepRun,
    decide,
    existing_runs,
    newest_checkpoint_epoch,
    parse_list,
    parse_seeds,
    plan_sweep,
    target_epochs,
)
from rsd.sweep.run import (
    RunResult,
    final_cover_coords,
    last_line,
    redirect_output,
    run_group,
    run_lock,
    run_one,
)

__all__ = [
    "ExistingRun",
    "FLAG_FIELDS",
    "LOCK_DIR",
    "LOG_FILE",
    "MAX_RUNS",
    "RunResult",
    "SweepRun",
    "decide",
    "describe_plan",
    "existing_runs",
    "final_cover_coords",
    "group_seeds",
    "last_line",
    "newest_checkpoint_epoch",
    "parse_list",
    "parse_seeds",
    "plan_sweep",
    "redirect_output",
    "run_local",
    "run_group",
    "run_lock",
    "run_one",
    "split_finished",
    "summary",
    "target_epochs",
    "threads_per_run",
    "with_threads",
]
