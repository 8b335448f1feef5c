"""The run folder is a boundary: nothing `rsd` runs creates, changes or deletes anything outside the folder it was
given, symbolic links included.

Each case puts a symbolic link where a run file or folder should be (pointing at a file or folder outside the
run), runs the command a user would run next, and checks, by hashing the whole tree around the run before and
after, that the command refused with exit 2 and one `rsd: error:` line and that nothing changed, inside the run
or outside it. The other cases are sizes and paths that used to crash or write somewhere else: an `--plot` that
names a folder or a full device, a deleted checksum beside an edited table, absurd thread counts and depths.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import polars as pl
import pytest

from rsd.training.trainer import train
from tests._cli_helpers import one_error_line, run_main
from tests._tiny_train import tiny_config


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    """A tiny METRA run: 2 epochs, a checkpoint after each."""
    root = tmp_path_factory.mktemp("base")
    return train(tiny_config(root, "metra", epochs=2, checkpoint_every=1))


def tree_state(root: Path) -> dict[str, str]:
    """Every entry under ``root`` (links not followed): a link's target, a file's sha256, a folder's mark."""
    state = {}
    for dirpath, dirs, files in os.walk(root, followlinks=False):
        for name in dirs + files:
            p = Path(dirpath) / name
            key = str(p.relative_to(root))
            if p.is_symlink():
                state[key] = "link -> " + os.readlink(p)
            elif p.is_dir():
                state[key] = "dir"
            else:
                state[key] = hashlib.sha256(p.read_bytes()).hexdigest()
    return state




@pytest.fixture
def world(base_run, tmp_path):
    """A copy of the base run in ``tmp_path/runs/``, and a folder ``tmp_path/outside/`` with a file in it."""
    run = tmp_path / "runs" / base_run.name
    shutil.copytree(base_run, run)
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.txt").write_text("a user's file\n")
    return run, outside


def _link_lock(run: Path, outside: Path) -> None:  # F1: truncated the file the link pointed at
    (run / ".lock").unlink(missing_ok=True)
    (run / ".lock").symlink_to(outside / "precious.txt")


def _link_checkpoints(run: Path, outside: Path) -> None:  # F2: checkpoints written there, a folder deleted
    shutil.move(run / "checkpoints", outside / "checkpoints")
    (run / "checkpoints").symlink_to(outside / "checkpoints")


def _link_pictures(run: Path, outside: Path) -> None:  # F10: rsd video / rsd eval wrote there
    (outside / "pictures").mkdir()
    (run / "pictures").symlink_to(outside / "pictures")


def _link_table(run: Path, outside: Path) -> None:  # a table replaced through its link
    shutil.move(run / "metrics.csv", outside / "metrics.csv")
    (run / "metrics.csv").symlink_to(outside / "metrics.csv")


def _link_inside_checkpoint(run: Path, outside: Path) -> None:  # pruning deletes old checkpoints' files
    (run / "checkpoints" / "epoch_000001" / "extra").symlink_to(outside / "precious.txt")


LINKS = {"lock": _link_lock, "checkpoints": _link_checkpoints, "pictures": _link_pictures,
         "table": _link_table, "inside-a-checkpoint": _link_inside_checkpoint}


def _commands(run: Path, tmp_path: Path) -> dict[str, list]:
    return {
        "resume": ["train", "--resume", run, "--steps", 4 * 4 * 50],
        "resume --restart": ["train", "--resume", run, "--restart", "--steps", 4 * 4 * 50],
        "eval": ["eval", run, "--no-goals", "--protocol", "authors"],
        "video": ["video", run, "--skills", 1, "--steps", 2, "--size", 32],
    }


@pytest.mark.parametrize("command", ["resume", "resume --restart", "eval", "video"])
@pytest.mark.parametrize("link", list(LINKS))
def test_a_link_in_a_run_is_refused_and_nothing_changes(world, tmp_path, capsys, link, command):
    run, outside = world
    LINKS[link](run, outside)
    before = tree_state(tmp_path)
    code, _, err = run_main(_commands(run, tmp_path)[command], capsys)
    assert code == 2, err
    assert "symbolic link" in one_error_line(err)
    assert tree_state(tmp_path) == before
    assert (outside / "precious.txt").read_text() == "a user's file\n"


def test_a_run_reached_through_a_link_is_the_folder_named(world, tmp_path, capsys):
    """The run folder itself may be a link (the user named it): writing inside its target is writing inside it."""
    run, outside = world
    alias = tmp_path / "alias"
    alias.symlink_to(run)
    code, _, err = run_main(["train", "--resume", alias, "--steps", 3 * 4 * 50], capsys)
    assert code == 0, err
    assert pl.read_parquet(run / "metrics.parquet")["epoch"].to_list() == [1, 2, 3]
    assert tree_state(outside) == {"precious.txt": hashlib.sha256(b"a user's file\n").hexdigest()}


# ---------------------------------------------------------------- --plot writes exactly the path it names


def test_plot_refuses_a_folder(world, tmp_path, capsys):
    run, _ = world
    target = tmp_path / "plots"
    target.mkdir()
    before = tree_state(tmp_path)
    code, _, err = run_main(["analyze", run, "--plot", target], capsys)
    assert code == 2 and "is a folder" in one_error_line(err)
    assert tree_state(tmp_path) == before
    assert not (tmp_path / "plots.png").exists()


def test_plot_writes_exactly_the_path_it_names(world, tmp_path, capsys):
    run, _ = world
    for name in ("curves", "curves.png", "curves.svg"):
        code, _, err = run_main(["analyze", run, "--plot", tmp_path / name], capsys)
        assert code == 0, err
        assert (tmp_path / name).stat().st_size > 0
    assert not (tmp_path / "curves.png.png").exists() and (tmp_path / "curves").read_bytes()[:4] == b"\x89PNG"
    code, _, err = run_main(["analyze", run, "--plot", tmp_path / "curves.xyz"], capsys)
    assert code == 2 and "unknown picture format" in one_error_line(err)


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full (Linux)")
def test_plot_to_a_full_device_fails_with_its_reason(world, capsys):
    run, _ = world
    code, _, err = run_main(["analyze", run, "--plot", "/dev/full"], capsys)
    assert code == 2 and "no space left on device" in one_error_line(err)
    assert not Path("/dev/full.png").exists()


# ---------------------------------------------------------------- a checksum deleted beside an edited table


def test_a_deleted_checksum_beside_an_edited_table_is_refused(world, tmp_path, capsys):
    run, _ = world
    (run / "metrics.parquet.sha256").unlink()
    frame = pl.read_parquet(run / "metrics.parquet")
    frame.with_columns(pl.col("env_steps") * 2).write_parquet(run / "metrics.parquet")
    before = tree_state(tmp_path)
    code, _, err = run_main(["train", "--resume", run, "--steps", 3 * 4 * 50], capsys)
    assert code == 2 and "metrics.parquet.sha256 missing" in one_error_line(err)
    assert tree_state(tmp_path) == before


@pytest.mark.parametrize("table", ["metrics.csv", "metrics.parquet"])
def test_a_table_deleted_with_its_checksum_is_refused(world, tmp_path, capsys, table):
    run, _ = world
    (run / table).unlink()
    (run / (table + ".sha256")).unlink()
    before = tree_state(tmp_path)
    code, _, err = run_main(["train", "--resume", run, "--steps", 3 * 4 * 50], capsys)
    assert code == 2, err
    one_error_line(err)
    assert tree_state(tmp_path) == before


# ---------------------------------------------------------------- sizes that crashed or hung


@pytest.mark.parametrize("args, needle", [
    (["--set", "torch_threads=100000"], "torch_threads must be <="),
    (["--set", "torch_threads=30000"], "torch_threads must be <="),
    (["--set", "hidden_dim=16", "hidden_layers=100000"], "hidden_layers must be <= 64"),
    (["--set", "trajectories_per_epoch=1000000"], "trajectories_per_epoch must be <="),
    (["--set", "buffer_size=1e12"], "buffer_size = 1000000000000"),  # the run is shorter than the buffer
])
def test_sizes_that_crashed_or_hung_exit_2_before_a_folder_exists(tmp_path, capsys, args, needle):
    out = tmp_path / "runs"
    code, _, err = run_main(["train", "--env", "pointmaze-large", "--method", "metra", *args, "--out", out], capsys)
    assert code == 2
    assert needle in one_error_line(err)
    assert not out.exists()


def test_torch_threads_up_to_the_bound_are_accepted():
    from rsd.config import make_config, max_torch_threads, validate

    validate(make_config("cpu", "metra", "pointmaze-large", torch_threads=max_torch_threads()))
