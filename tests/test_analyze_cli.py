"""`rsd analyze`: output formats, --plot, notes and warnings, exit 2 on bad input, no torch import."""

import io
import json
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest
from _analysis_runs import both, cover_evals, goal_evals, write_run

from rsd import analysis, cli
from rsd.analysis import stats

TESTS = Path(__file__).resolve().parent


@pytest.fixture
def runs_dir(tmp_path):
    """rsd × 2 seeds (covers 4/6 at 2000, 6/10 at 4000) and metra × 1 seed, in two envs for the plot."""
    root = tmp_path / "runs"
    write_run(root, method="rsd", seed=0, covers={1: 4.0, 3: 6.0})
    write_run(root, method="rsd", seed=1, covers={1: 6.0, 3: 10.0})
    write_run(root, method="metra", seed=0, covers={1: 3.0, 3: 5.0})
    write_run(root, "antmaze-medium", "rsd", 0, covers={1: 2.0, 3: 3.0})
    return root


def analyze(capsys, *args):
    code = cli.main(["analyze", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def test_default_table_is_aligned_text_with_mean_and_std(runs_dir, capsys):
    code, out, err = analyze(capsys, runs_dir)
    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith("CoverCoords (authors protocol), last evaluation of each run")
    assert lines[1].split() == ["env", "method", "CoverCoords", "95", "%", "CI", "n", "evaluated", "at"]
    assert set(lines[2]) <= {"-", " "}
    row = next(line for line in lines if "pointmaze-large" in line and "rsd" in line)
    # mean 8, std √8; the bootstrap means of (6, 10) are 6, 8 or 10
    assert row.split() == ["pointmaze-large", "rsd", "8.0", "±", "2.8", "[6.0,", "10.0]", "2", "4,000"]
    metra = next(line for line in lines if "metra" in line)
    assert metra.split() == ["pointmaze-large", "metra", "5.0", "–", "1", "4,000"]  # one seed: no std, no CI
    # Columns line up: every data row is as wide as the header rule.
    assert len({len(line) for line in lines[1:] if line.strip()}) <= 2
    assert "rsd analyze: 4 runs" in err
    assert "no run has eval.parquet" in err and "zero-shot" in err


def test_at_steps_accepts_1e6_style_numbers_and_commas(runs_dir, capsys):
    code, out, _ = analyze(capsys, runs_dir, "--at-steps", "2e3", "3_000,4000")
    assert code == 0
    data = [line.split() for line in out.splitlines()[3:] if line.strip()]
    assert [r[0] for r in data] == ["2,000"] * 3 + ["3,000"] * 3 + ["4,000"] * 3
    assert ["3,000", "pointmaze-large", "rsd", "5.0", "±", "1.4", "[4.0,", "6.0]", "2", "2,000"] in data


def test_csv_of_one_table_is_plain_csv(runs_dir, capsys):
    code, out, _ = analyze(capsys, runs_dir, "--format", "csv", "--table", "curves")
    assert code == 0
    frame = pl.read_csv(io.StringIO(out))
    assert frame.columns == ["env", "method", "env_steps", "mean", "std", "n_seeds"]
    rsd = frame.filter((pl.col("env") == "pointmaze-large") & (pl.col("method") == "rsd"))
    assert rsd["mean"].to_list() == [5.0, 8.0]
    assert frame.filter(pl.col("method") == "metra")["std"].to_list() == [None, None]


def test_csv_of_several_tables_titles_each(runs_dir, capsys):
    code, out, _ = analyze(capsys, runs_dir, "--format", "csv", "--table", "cover,runs")
    assert code == 0
    blocks = out.split("\n\n")
    assert blocks[0].startswith("# cover: ") and blocks[1].startswith("# runs: ")
    runs = pl.read_csv(io.StringIO(blocks[1]), comment_prefix="#")
    assert runs.height == 4 and "last_cover" in runs.columns


def test_markdown_tables(runs_dir, capsys):
    code, out, _ = analyze(capsys, runs_dir, "--format", "markdown", "--table", "cover", "--by", "method")
    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith("### CoverCoords")
    assert lines[2] == "| method | CoverCoords | 95 % CI | n | evaluated at |"
    assert lines[3] == "|:---|---:|---:|---:|---:|"
    low, high = stats.bootstrap_mean_ci([6.0, 10.0, 3.0])
    # (6 + 10 + 3) / 3, std of (6, 10, 3)
    assert f"| rsd | 6.3 ± 3.5 | [{low:.1f}, {high:.1f}] | 3 | 4,000 |" in lines


def test_paired_table_needs_at_steps_and_compares_by_seed(runs_dir, capsys):
    code, out, err = analyze(capsys, runs_dir, "--table", "paired")
    assert code == 0 and "give --at-steps" in err
    code, out, err = analyze(capsys, runs_dir, "--table", "paired", "--at-steps", "4000", "--format", "csv")
    assert code == 0
    header, row = out.splitlines()[:2]
    assert header.startswith("steps,env,a,b,n_pairs,mean_diff")
    assert row.startswith("4000,pointmaze-large,metra,rsd,1,-1.0,,,1.0,0,1")  # seed 0 only: 5 vs 6


def test_zero_shot_and_eval_cover_tables_with_eval_parquet(tmp_path, capsys):
    for seed, goals in enumerate([[(1.0, True), (3.0, False)], [(2.0, True), (4.0, True)]]):
        evals = both(goal_evals({(1, "rsd", "early-stop"): goals}, seed=seed),
                     cover_evals({(1, "authors"): [[(0, 0), (0, seed)]]}, seed=seed))
        write_run(tmp_path, seed=seed, covers={1: 3.0}, evals=evals)
    code, out, err = analyze(capsys, tmp_path)
    assert code == 0
    assert "Zero-shot goal reaching" in out and "CoverCoords from eval.parquet" not in out  # not by default
    code, out, err = analyze(capsys, tmp_path, "--table", "zero-shot,eval-cover")
    assert "Zero-shot goal reaching" in out and "CoverCoords from eval.parquet" in out
    zero_shot = out.split("Zero-shot goal reaching")[1].splitlines()
    assert zero_shot[1].split() == ["env", "method", "protocol", "success_rule", "FD", "AR", "AR", "95", "%", "CI",
                                    "n", "goals", "evaluated", "at"]
    row = zero_shot[3].split()
    assert row[:10] == ["pointmaze-large", "rsd", "rsd", "early-stop", "2.50", "±", "0.71", "0.750", "±", "0.354"]
    assert row[-3:] == ["2", "2", "1,000"]  # after AR's bootstrap interval of the mean of 0.5 and 1
    eval_cover = out.split("CoverCoords from eval.parquet")[1].splitlines()
    assert eval_cover[3].split() == ["pointmaze-large", "rsd", "authors", "1.5", "±", "0.7", "2", "1", "1,000"]
    assert "note" not in err


def test_zero_shot_at_steps_with_the_paired_ar_table(tmp_path, capsys):
    for method, ars in (("rsd", (True, True)), ("metra", (False, True))):
        for seed, success in enumerate(ars):
            protocol = "rsd" if method == "rsd" else "metra-d"
            evals = goal_evals({(1, protocol, "early-stop"): [(1.0, success)]}, method=method, seed=seed)
            write_run(tmp_path, method=method, seed=seed, covers={1: 3.0}, evals=evals)
    code, out, err = analyze(capsys, tmp_path, "--at-steps", "2000", "--table", "zero-shot,paired")
    assert code == 0
    assert "Zero-shot goal reaching (eval.parquet) at env steps" in out
    paired = out.split("Zero-shot AR, groups")[1].splitlines()
    assert paired[1].split()[:5] == ["steps", "env", "success_rule", "a", "b"]
    assert paired[3].split()[:9] == ["2,000", "pointmaze-large", "early-stop", "metra,", "metra-d", "rsd,", "rsd",
                                     "-0.500", "[-1.000,"]
    code, out, _ = analyze(capsys, tmp_path, "--at-steps", "2000", "--table", "zero-shot")
    assert code == 0 and "Zero-shot AR, groups" not in out  # the paired tables only when asked for


def test_plot_writes_a_png(runs_dir, tmp_path, capsys):
    out_png = tmp_path / "plots" / "coverage.png"
    code, _, err = analyze(capsys, runs_dir, "--plot", out_png, "--align", "carry")
    assert code == 0
    data = out_png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert f"wrote {out_png}" in err


def test_plot_with_no_evaluations_still_writes_a_figure(tmp_path, capsys):
    write_run(tmp_path, epochs=2, total_epochs=10)  # in progress, not evaluated yet
    out_png = tmp_path / "empty.png"
    code, _, err = analyze(capsys, tmp_path, "--plot", out_png)
    assert code == 0 and out_png.stat().st_size > 0
    assert "no periodic CoverCoords evaluation" in err


def test_broken_runs_are_warned_about_and_the_rest_analysed(runs_dir, capsys):
    broken = next(runs_dir.glob("*__metra__*"))
    (broken / "metrics.parquet").write_bytes(b"not parquet")
    code, out, err = analyze(capsys, runs_dir)
    assert code == 0
    assert f"rsd: warning: skipped {broken}: metrics.parquet: corrupt" in err  # fails its checksum
    assert "metra" not in out and "rsd analyze: 3 runs, 1 skipped" in err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--by", "env,colour"], "unknown key 'colour'"),
        (["--by", "methd"], "did you mean method"),
        (["--at-steps", "lots"], "invalid env steps 'lots'"),
        (["--at-steps", "1.5"], "a whole number"),
        (["--format", "xml"], "invalid choice: 'xml'"),
        (["--table", "fig4"], "unknown table 'fig4'"),
        (["--protocol", "lsd"], "invalid choice: 'lsd'"),
    ],
)
def test_bad_arguments_exit_2(runs_dir, capsys, args, message):
    code, out, err = analyze(capsys, runs_dir, *args)
    assert code == 2
    assert message in err and out == ""


def test_no_run_folders_exit_2(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    code, out, err = analyze(capsys, tmp_path / "empty", tmp_path / "missing")
    assert code == 2 and out == ""
    assert f"rsd: error: no usable run folders in {tmp_path / 'empty'}, {tmp_path / 'missing'}" in err
    assert f"{tmp_path / 'empty'}: no run folders in it" in err
    assert f"{tmp_path / 'missing'}: does not exist" in err


def test_only_broken_runs_exit_2(tmp_path, capsys):
    folder = write_run(tmp_path, covers={0: 1.0})
    (folder / "config.json").write_text("{")
    code, _, err = analyze(capsys, tmp_path)
    assert code == 2
    assert "rsd: error: no usable run folders" in err and "config.json: unreadable" in err


def test_a_config_field_missing_from_old_runs_is_an_error_not_a_crash(tmp_path, capsys):
    folder = write_run(tmp_path, covers={0: 1.0})
    data = json.loads((folder / "config.json").read_text())
    del data["config"]["kl_mode"]  # a run written before the field existed
    (folder / "config.json").write_text(json.dumps(data))
    code, _, err = analyze(capsys, tmp_path, "--by", "kl_mode")
    assert code == 2 and "rsd: error: cannot group by kl_mode" in err


def test_analysis_and_the_command_never_import_torch(runs_dir, tmp_path):
    script = f"""
import sys
import rsd.analysis, rsd.cli.analyze
assert "torch" not in sys.modules, "import rsd.analysis pulled in torch"
from rsd import analysis, cli
code = cli.main(["analyze", {str(runs_dir)!r}, "--table", "cover,curves,runs,zero-shot",
                 "--plot", {str(tmp_path / "p.png")!r}])
assert code == 0, code
assert "torch" not in sys.modules, "rsd analyze pulled in torch"
print("clean")
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=TESTS, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().endswith("clean")


def test_a_field_added_after_a_run_was_written_groups_by_the_value_that_run_had(tmp_path, capsys):
    old = write_run(tmp_path, seed=0, covers={0: 1.0})
    data = json.loads((old / "config.json").read_text())
    del data["config"]["baseline_settings"]  # written before the field existed: it ran with shared settings
    (old / "config.json").write_text(json.dumps(data))
    write_run(tmp_path, seed=1, covers={0: 3.0})
    runs = analysis.load_runs([tmp_path])
    assert sorted(runs.runs["baseline_settings"].to_list()) == ["shared", "shared"]
    code, out, _ = analyze(capsys, tmp_path, "--by", "baseline_settings", "--table", "cover", "--format", "csv")
    assert code == 0 and "shared" in out and "null" not in out


def test_unreadable_folders_and_files_are_skipped_with_a_warning(tmp_path, capsys, monkeypatch):
    """A folder or a metrics file this user may not read (chmod 000, /proc under `rsd analyze /`) costs that run
    only. Permission bits do not bind root, so the refusal is injected where the file system would raise it."""
    import pathlib

    from rsd.storage import runfiles

    good = write_run(tmp_path / "runs", "pointmaze-large", "rsd", 0, covers={0: 10.0})
    locked = write_run(tmp_path / "runs", "pointmaze-large", "rsd", 1, covers={0: 10.0})
    unreadable = write_run(tmp_path / "runs", "pointmaze-large", "rsd", 2, covers={0: 10.0})
    real_stat, real_sha = pathlib.Path.stat, runfiles.file_sha256

    def stat(self, *a, **k):
        if str(self).startswith(str(locked) + "/"):
            raise PermissionError(13, "Permission denied", str(self))
        return real_stat(self, *a, **k)

    def sha(path):
        if str(path).startswith(str(unreadable) + "/metrics"):
            raise PermissionError(13, "Permission denied", str(path))
        return real_sha(path)

    monkeypatch.setattr(pathlib.Path, "stat", stat)
    monkeypatch.setattr(runfiles, "file_sha256", sha)
    code = cli.main(["analyze", str(tmp_path / "runs"), "--format", "csv"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "Traceback" not in err
    assert f"rsd: warning: skipped {locked}" in err and "permission denied" in err
    assert f"rsd: warning: skipped {unreadable}" in err
    assert good.name in out or "pointmaze-large" in out


def test_analyze_of_the_root_folder_does_not_crash(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = cli.main(["analyze", "/proc/self", "--format", "csv"])
    _, err = capsys.readouterr()
    assert code == 2 and "Traceback" not in err and "no usable run folders" in err


def test_at_steps_beyond_any_run_is_refused(tmp_path, capsys):
    run = write_run(tmp_path / "runs", "pointmaze-large", "rsd", 0, covers={0: 10.0})
    code = cli.main(["analyze", str(run), "--at-steps", "1e100"])
    _, err = capsys.readouterr()
    assert code == 2 and "at most 2**53" in err and "Traceback" not in err


def test_a_run_resumed_to_more_steps_shows_its_new_target(tmp_path, capsys):
    from rsd.training.trainer import train
    from tests._tiny_train import tiny_config

    run = train(tiny_config(tmp_path, "metra", epochs=2, checkpoint_every=1))
    assert cli.main(["train", "--resume", str(run), "--steps", str(3 * 4 * 50)]) == 0
    capsys.readouterr()
    code = cli.main(["analyze", str(run), "--table", "runs", "--format", "csv"])
    out, err = capsys.readouterr()
    assert code == 0, err
    row = pl.read_csv(io.StringIO(out)).row(0, named=True)
    assert (row["last_env_steps"], row["total_env_steps"], row["complete"]) == (600, 600, True)


def test_analyze_warns_about_mixed_code_and_repeated_seeds(tmp_path, capsys):
    import json as _json

    a = write_run(tmp_path / "runs", "pointmaze-large", "rsd", 0, covers={0: 10.0})
    b = write_run(tmp_path / "runs", "pointmaze-large", "rsd", 1, covers={0: 12.0})
    for run, commit in ((a, "1" * 40), (b, "2" * 40)):
        data = _json.loads((run / "config.json").read_text())
        data["git_commit"] = commit
        (run / "config.json").write_text(_json.dumps(data))
    assert cli.main(["analyze", str(tmp_path / "runs")]) == 0
    err = capsys.readouterr().err
    assert "mixes runs made by different code" in err and "1111111" in err and "2222222" in err
    write_run(tmp_path / "runs", "pointmaze-large", "rsd", 1, covers={0: 13.0}, name="again__seed1")
    assert cli.main(["analyze", str(tmp_path / "runs")]) == 0
    err = capsys.readouterr().err
    assert "has 2 runs of seed 1" in err
    capsys.readouterr()
    c = write_run(tmp_path / "clean", "pointmaze-large", "rsd", 0, covers={0: 10.0})
    assert cli.main(["analyze", str(c)]) == 0
    assert "warning" not in capsys.readouterr().err
