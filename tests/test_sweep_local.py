"""`rsd sweep` local backend: parallel tiny runs, a failing run does not stop the others, a re-run resumes.

Every run is a spawned process (a few seconds of imports each), so the configurations are tiny: 4 paths of
50 steps per epoch, 3 or 6 epochs.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import polars as pl

from rsd import cli, sweep
from rsd import config as C
from tests._tiny_train import tiny_config

PER_EPOCH = 4 * 50
#: tiny_config's settings as --set items (seed, out and the run length come from the sweep's own flags).
TINY_SETS = [f"{k}={v}" for k, v in C.to_dict(tiny_config(Path("unused"))).items()
             if k in ("trajectories_per_epoch", "max_path_length", "min_buffer_size", "buffer_size", "batch_size",
                      "hidden_dim", "grad_steps_per_epoch", "population_size", "gen_steps", "stage_repeat",
                      "checkpoint_every", "eval_every")]


def sweep_main(capsys, out: Path, epochs: int, *extra: str) -> tuple[int, str]:
    argv = ["sweep", "--env", "pointmaze-large", "--method", "rsd,metra", "--seeds", "0", "--jobs", "2",
            "--steps", str(epochs * PER_EPOCH), "--out", str(out), "--set", *TINY_SETS, *extra]
    code = cli.main(argv)
    text, err = capsys.readouterr()
    return code, text + err


def run_folders(out: Path) -> list[Path]:
    return sorted(p.parent for p in out.glob("*/config.json"))


def test_two_jobs_then_a_longer_rerun_resumes_and_a_third_skips(tmp_path, capsys):
    out = tmp_path / "runs"
    code, text = sweep_main(capsys, out, 3)
    assert code == 0, text
    assert text.count("] ok ") == 2 and "new run, 3 epochs" in text, text
    folders = run_folders(out)
    assert [f.name.split("__")[1] for f in folders] == ["metra", "rsd"]
    first = {f: pl.read_parquet(f / "metrics.parquet") for f in folders}
    for folder in folders:
        log = (folder / "train.log").read_text()
        assert log.startswith("rsd sweep: new run") and str(folder) in log

    # Same sweep, twice as long: both runs continue in their folders from the epoch-3 checkpoint.
    code, text = sweep_main(capsys, out, 6)
    assert code == 0, text
    assert text.count("resumed from epoch 3, 6 epochs") == 2, text
    assert "sweep: 2 ok (2 resumed)" in text
    assert run_folders(out) == folders
    for folder in folders:
        metrics = pl.read_parquet(folder / "metrics.parquet")
        assert metrics["epoch"].to_list() == list(range(1, 7))
        # The first three rows are the ones the first sweep wrote (wall times included): kept, not retrained.
        assert metrics.head(3).select(first[folder].columns).equals(first[folder]), folder
        assert "resuming" in (folder / "train.log").read_text()

    code, text = sweep_main(capsys, out, 6)
    assert code == 0, text
    assert text.count("] skipped  ") == 2 and "finished (6 of 6 epochs)" in text, text
    assert run_folders(out) == folders


def test_a_failing_run_does_not_stop_the_other(tmp_path):
    good, bad = sweep.plan_sweep(["pointmaze-large"], ["metra"], [0, 1], steps=3 * PER_EPOCH, overrides=TINY_SETS,
                                 out=str(tmp_path / "runs"))
    # lr_q = 1e30: Adam moves every Q weight by ~1e30 on the first update, so the run diverges in epoch 0.
    bad.cfg = dataclasses.replace(bad.cfg, lr_q=1e30)
    results = {r.label: r for r in sweep.run_local([bad, good], jobs=2)}
    assert results[good.label].status == "ok", results[good.label]
    failed = results[bad.label]
    assert failed.status == "failed" and failed.error.startswith("TrainingDiverged: non-finite"), failed
    assert failed.line().startswith("failed   pointmaze-large__metra__1  TrainingDiverged")
    assert "Traceback" in (Path(failed.run_dir) / "train.log").read_text()
    assert pl.read_parquet(Path(results[good.label].run_dir) / "metrics.parquet").height == 3
    assert sweep.summary(list(results.values())) == "sweep: 1 ok, 1 failed"


def test_exit_code_is_1_when_a_run_fails(tmp_path, capsys):
    code = cli.main(["sweep", "--env", "pointmaze-large", "--method", "metra", "--steps", str(PER_EPOCH),
                     "--out", str(tmp_path / "runs"), "--set", *TINY_SETS, "lr_q=1e30"])
    text = capsys.readouterr().out
    assert code == 1, text
    assert "[1/1] failed" in text and "sweep: 0 ok, 1 failed" in text


def _children(pid: int) -> set[int]:
    """The pids whose parent is ``pid`` (Linux /proc)."""
    found = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.add(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_sigterm_stops_the_workers_instead_of_leaving_them_training(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "runs"
    argv = [sys.executable, "-m", "rsd", "sweep", "--env", "pointmaze-large", "--method", "metra", "--seeds", "0-1",
            "--jobs", "2", "--steps", str(10_000 * PER_EPOCH), "--out", str(out), "--set", *TINY_SETS]
    sweep_proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    workers: set[int] = set()
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(list(out.glob("*/metrics.csv"))) < 2:
            workers |= {p for p in _children(sweep_proc.pid) if _alive(p)}
            time.sleep(0.5)
        assert len(list(out.glob("*/metrics.csv"))) == 2, "both runs should be training"
        workers |= {p for p in _children(sweep_proc.pid) if _alive(p)}
        assert len(workers) >= 2
        sweep_proc.send_signal(signal.SIGTERM)
        text, _ = sweep_proc.communicate(timeout=90)
        assert sweep_proc.returncode == 130, text
        assert "interrupted" in text and "run the same command again" in text
        # Children exit with the sweep; multiprocessing's resource tracker (also a child) may take a moment to
        # notice its pipe closed. A worker left training would still be alive long after these 10 s.
        settle = time.monotonic() + 10
        while [p for p in workers if _alive(p)] and time.monotonic() < settle:
            time.sleep(0.2)
        assert not [p for p in workers if _alive(p)], "workers outlived the sweep"
    finally:  # whatever failed above, leave no process behind
        for pid in [sweep_proc.pid, *workers]:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        sweep_proc.wait()


def test_a_sweep_whose_runs_are_all_busy_says_so_and_exits_1(tmp_path, capsys):
    from rsd import cli
    from rsd import sweep as sweep_mod
    from rsd.sweep.run import run_lock

    out = str(tmp_path / "runs")
    (planned,) = sweep_mod.plan_sweep(["pointmaze-large"], ["metra"], [0], preset="cpu", steps=4800, overrides=[],
                                      out=out)
    with run_lock(planned.cfg) as held:  # another process training this run, as far as the sweep can tell
        assert held
        code = cli.main(["sweep", "--env", "pointmaze-large", "--method", "metra", "--seeds", "0", "--steps", "4800",
                         "--out", out])
    captured = capsys.readouterr()
    assert code == 1
    assert "1 of 1 runs were busy" in captured.out + captured.err
