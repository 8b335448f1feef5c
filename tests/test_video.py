"""`rsd video`: a grid of labelled skill rollouts, as MP4 or GIF, written atomically; bad requests exit 2."""

from __future__ import annotations

import imageio.v2 as imageio
import numpy as np
import pytest

from rsd import cli
from rsd.training.trainer import train
from rsd.viz.video import label, tile_grid
from tests._tiny_train import tiny_config


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return train(tiny_config(tmp_path_factory.mktemp("video"), "metra", epochs=2, checkpoint_every=2))


def video(capsys, *args):
    code = cli.main(["video", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_a_grid_of_skills_with_one_frame_per_kept_step(run, tmp_path, capsys, suffix):
    out = tmp_path / f"skills{suffix}"
    code, stdout, err = video(capsys, run, "--skills", 4, "--steps", 6, "--size", 48, "--out", out)
    assert code == 0, err
    assert stdout.strip() == f"video: {out}"
    frames = [f for f in imageio.get_reader(out)]  # (list() trips over the reader's infinite length hint)
    # the reset and 6 steps (Pillow's GIF writer merges consecutive identical frames)
    assert len(frames) == 7 if suffix == ".mp4" else 2 <= len(frames) <= 7
    assert frames[0].shape[:2] == (96, 96)  # 2 x 2 tiles of 48 px
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_default_output_goes_into_the_run_folder(run, capsys):
    code, stdout, err = video(capsys, run, "--skills", 1, "--steps", 2, "--size", 32)
    assert code == 0, err
    assert (run / "pictures" / "skills_epoch_000002.mp4").is_file()


@pytest.mark.parametrize("args, message", [
    (["--out", "skills.avi"], "must end in .mp4 or .gif"),
    (["--skills", "0"], "skills must be an int >= 1"),
    (["--skills", "65"], "at most 64"),
    (["--checkpoint", "7"], "no checkpoint at epoch 7"),
    (["--out", "/nonexistent-folder/x.mp4"], "does not exist"),
])
def test_bad_requests_exit_2(run, capsys, args, message):
    code, _, err = video(capsys, run, *args)
    assert code == 2 and message in err and "Traceback" not in err


def test_tiles_and_labels():
    tiles = [np.full((4, 6, 3), v, np.uint8) for v in (10, 20, 30)]
    grid = tile_grid(tiles, columns=2)
    assert grid.shape == (8, 12, 3)
    assert grid[0, 0, 0] == 10 and grid[0, 6, 0] == 20 and grid[4, 0, 0] == 30 and grid[4, 6, 0] == 0
    frame = np.full((40, 120, 3), 128, np.uint8)
    assert not np.array_equal(label(frame, "z=(+0.10)"), frame)


def test_discrete_skills_get_one_tile_each_in_order(tmp_path, capsys):
    run = train(tiny_config(tmp_path, "metra", epochs=2, checkpoint_every=2, skill_type="discrete", skill_dim=3))
    out = tmp_path / "grid.gif"
    code, _, err = video(capsys, run, "--skills", "9", "--steps", "2", "--size", "32", "--out", out)
    assert code == 0, err
    frame = imageio.mimread(out)[0]
    # 3 distinct one-hot skills (not 9 random draws): a 2 × 2 grid of 32-pixel tiles.
    assert frame.shape[:2] == (64, 64)
