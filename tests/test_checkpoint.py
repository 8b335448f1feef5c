"""Checkpoints: atomic layout, round trip, refusal of damaged or foreign ones, latest-valid search, pruning."""

import json
import random

import numpy as np
import pytest
import torch

import rsd
from rsd import config as C
from rsd._core import TransitionBuffer
from rsd.storage import checkpoint as ck
from rsd.storage.checkpoint import CheckpointError
from rsd.storage.runlog import RunDir


@pytest.fixture
def run(tmp_path):
    return RunDir.create(C.make_config("cpu", "rsd", "pointmaze-large", out=str(tmp_path)))


@pytest.fixture
def replay(path_factory):
    buf = TransitionBuffer(1000, 4, 2, 2, seed=3)
    for tag in range(3):
        obs, nxt, act, skills, dones = path_factory(20, 4, 2, 2, tag)
        buf.add_paths(obs[None], nxt[None], act[None], skills[None], dones[None])
    return buf


def torch_state(epoch=0):
    net = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(net.parameters())
    net(torch.ones(1, 3)).sum().backward()
    opt.step()
    return {
        "epoch": epoch,
        "net": net.state_dict(),
        "opt": opt.state_dict(),
        "torch_rng": torch.get_rng_state(),
        "numpy_rng": np.random.default_rng(epoch).bit_generator.state,
        "python_rng": random.Random(epoch).getstate(),
        "counters": {"env_steps": 4800 * epoch, "name": "x", "none": None, "flag": True},
    }


def test_round_trip(run, replay):
    state = torch_state(5)
    path = ck.save_checkpoint(run.path, 5, state, replay, run.config_hash)
    assert path == run.path / "checkpoints" / "epoch_000005"
    assert sorted(p.name for p in path.iterdir()) == ["manifest.json", "replay.rsdbuf", "state.pt"]
    loaded, buf = ck.load_checkpoint(path, run.config_hash)
    assert loaded["numpy_rng"] == state["numpy_rng"]
    assert loaded["python_rng"] == state["python_rng"]
    assert loaded["counters"] == state["counters"]
    assert torch.equal(loaded["torch_rng"], state["torch_rng"])
    for k, v in state["net"].items():
        assert torch.equal(loaded["net"][k], v)
    assert loaded["opt"]["state"][0]["step"] == state["opt"]["state"][0]["step"]
    # restoring the numpy generator continues the same stream
    g = np.random.default_rng()
    g.bit_generator.state = loaded["numpy_rng"]
    assert g.random() == np.random.default_rng(5).random()
    assert len(buf) == len(replay) and buf.rng_state() == replay.rng_state()
    idx = np.arange(len(replay))
    for key, value in replay.get(idx).items():
        np.testing.assert_array_equal(buf.get(idx)[key], value)


def test_manifest_contents(run, replay):
    path = ck.save_checkpoint(run.path, 1, torch_state(), replay, run.config_hash)
    m = json.loads((path / "manifest.json").read_text())
    assert m["epoch"] == 1 and m["config_hash"] == run.config_hash and m["rsd_version"] == rsd.__version__
    assert m["config"] == C.to_dict(run.config)  # taken from the run's config.json
    for name in ("state.pt", "replay.rsdbuf"):
        assert m["files"][name]["bytes"] == (path / name).stat().st_size
        assert len(m["files"][name]["sha256"]) == 64


def test_no_temporary_folders_left(run, replay):
    ck.save_checkpoint(run.path, 1, torch_state(), replay, run.config_hash)
    assert [p.name for p in (run.path / "checkpoints").iterdir()] == ["epoch_000001"]


def test_failed_save_leaves_no_checkpoint(run, replay, monkeypatch):
    def boom(path):
        raise OSError("disk full")

    class Broken:
        save = staticmethod(boom)

    with pytest.raises(OSError):
        ck.save_checkpoint(run.path, 2, torch_state(), Broken(), run.config_hash)
    assert list((run.path / "checkpoints").iterdir()) == []


def test_saving_the_same_epoch_again_replaces_it(run, replay):
    ck.save_checkpoint(run.path, 4, {"v": 1}, replay, run.config_hash)
    path = ck.save_checkpoint(run.path, 4, {"v": 2}, replay, run.config_hash)
    assert ck.load_checkpoint(path, run.config_hash)[0] == {"v": 2}
    assert [p.name for p in (run.path / "checkpoints").iterdir()] == ["epoch_000004"]


def test_missing_manifest_is_an_incomplete_write(run, replay):
    path = ck.save_checkpoint(run.path, 1, torch_state(), replay, run.config_hash)
    (path / "manifest.json").unlink()
    with pytest.raises(CheckpointError, match=r"manifest.json: missing — the checkpoint write did not complete"):
        ck.load_checkpoint(path, run.config_hash)


def test_flipped_byte_in_state_is_corrupt(run, replay):
    path = ck.save_checkpoint(run.path, 1, torch_state(), replay, run.config_hash)
    data = bytearray((path / "state.pt").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (path / "state.pt").write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=r"state.pt: corrupt \(sha256"):
        ck.load_checkpoint(path, run.config_hash)


def test_truncated_replay_is_reported(run, replay):
    path = ck.save_checkpoint(run.path, 1, torch_state(), replay, run.config_hash)
    f = path / "replay.rsdbuf"
    size = f.stat().st_size
    f.write_bytes(f.read_bytes()[: size // 2])
    with pytest.raises(CheckpointError, match=rf"replay.rsdbuf: truncated \({size // 2} of {size} bytes\)"):
        ck.load_checkpoint(path, run.config_hash)


def test_missing_file_is_reported(run, replay):
    path = ck.save_checkpoint(run.path, 1, torch_state(), replay, run.config_hash)
    (path / "replay.rsdbuf").unlink()
    with pytest.raises(CheckpointError, match="replay.rsdbuf: missing"):
        ck.load_checkpoint(path, run.config_hash)


def test_config_mismatch_names_the_fields(run, replay):
    path = ck.save_checkpoint(run.path, 1, torch_state(), replay, run.config_hash)
    other = C.make_config("cpu", "rsd", "pointmaze-large", batch_size=128, lr_phi=1e-4)
    with pytest.raises(CheckpointError, match="different configuration") as info:
        ck.load_checkpoint(path, C.config_hash(other), expected_config=other)
    assert "batch_size: 256 (checkpoint) vs 128 (now)" in str(info.value)
    assert "lr_phi" in str(info.value)
    assert "total_env_steps" not in str(info.value)


def test_version_mismatch_is_refused(run, replay, monkeypatch):
    path = ck.save_checkpoint(run.path, 1, torch_state(), replay, run.config_hash)
    monkeypatch.setattr(rsd._version, "__version__", "9.9.9")
    with pytest.raises(CheckpointError, match="written by rsd 0.1.0, this is rsd 9.9.9"):
        ck.load_checkpoint(path, run.config_hash)
    ck.load_checkpoint(path, run.config_hash, allow_version_mismatch=True)


def test_corrupt_manifest_and_wrong_epoch(run, replay):
    path = ck.save_checkpoint(run.path, 1, torch_state(), replay, run.config_hash)
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["epoch"] = 2
    (path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="says epoch 2"):
        ck.load_checkpoint(path, run.config_hash)
    (path / "manifest.json").write_text("{")
    with pytest.raises(CheckpointError, match="unreadable or corrupt"):
        ck.load_checkpoint(path, run.config_hash)


class Custom:
    """A class that weights_only unpickling does not allow."""


def test_state_with_arbitrary_objects_is_refused_by_weights_only(run, replay):
    path = ck.save_checkpoint(run.path, 1, {"obj": Custom()}, replay, run.config_hash)
    with pytest.raises(CheckpointError, match="state.pt: cannot be loaded"):
        ck.load_checkpoint(path, run.config_hash)


def test_latest_valid_skips_a_corrupt_newest(run, replay):
    for e in (10, 20, 30):
        ck.save_checkpoint(run.path, e, {"e": e}, replay, run.config_hash)
    newest = run.path / "checkpoints" / "epoch_000030"
    data = bytearray((newest / "state.pt").read_bytes())
    data[-1] ^= 1
    (newest / "state.pt").write_bytes(bytes(data))
    path, reasons = ck.latest_valid_checkpoint(run.path, run.config_hash)
    assert path == run.path / "checkpoints" / "epoch_000020"
    assert len(reasons) == 1 and "epoch_000030" in reasons[0] and "corrupt" in reasons[0]
    assert ck.load_checkpoint(path, run.config_hash)[0] == {"e": 20}


def test_latest_valid_skips_an_interrupted_write(run, replay):
    ck.save_checkpoint(run.path, 1, {"e": 1}, replay, run.config_hash)
    (run.path / "checkpoints" / "epoch_000002").mkdir()  # a crash before the manifest
    path, reasons = ck.latest_valid_checkpoint(run.path, run.config_hash)
    assert path.name == "epoch_000001" and "did not complete" in reasons[0]


def test_latest_valid_none(run, replay):
    assert ck.latest_valid_checkpoint(run.path, run.config_hash) == (None, [])
    ck.save_checkpoint(run.path, 1, {"e": 1}, replay, run.config_hash)
    path, reasons = ck.latest_valid_checkpoint(run.path, "0" * 64)
    assert path is None and "different configuration" in reasons[0]


def test_list_checkpoints_sorted_by_epoch(run, replay):
    for e in (3, 1000000, 20):
        ck.save_checkpoint(run.path, e, {}, replay, run.config_hash, keep_last=None)
    (run.path / "checkpoints" / ".tmp-epoch_000040-x").mkdir()
    assert [ck.checkpoint_epoch(p) for p in ck.list_checkpoints(run.path)] == [3, 20, 1000000]


def test_pruning_keeps_the_last_three(run, replay):
    for e in range(1, 7):
        ck.save_checkpoint(run.path, e, {"e": e}, replay, run.config_hash)
    assert [p.name for p in ck.list_checkpoints(run.path)] == ["epoch_000004", "epoch_000005", "epoch_000006"]


def test_pruning_keep_last_none_keeps_all(run, replay):
    for e in range(1, 6):
        ck.save_checkpoint(run.path, e, {}, replay, run.config_hash, keep_last=None)
    assert len(ck.list_checkpoints(run.path)) == 5


def test_pruning_never_deletes_the_newest_valid(run, replay):
    for e in (1, 2):
        ck.save_checkpoint(run.path, e, {"e": e}, replay, run.config_hash, keep_last=None)
    # three newer checkpoints that are all broken
    for e in (3, 4, 5):
        (run.path / "checkpoints" / ck.checkpoint_name(e)).mkdir()
    deleted = ck.prune_checkpoints(run.path, 3, run.config_hash)
    assert [p.name for p in deleted] == ["epoch_000001"]
    assert [p.name for p in ck.list_checkpoints(run.path)] == [
        "epoch_000002", "epoch_000003", "epoch_000004", "epoch_000005"
    ]
    assert ck.latest_valid_checkpoint(run.path, run.config_hash)[0].name == "epoch_000002"


def test_pruning_removes_leftover_temporary_folders(run, replay):
    (run.path / "checkpoints" / ".tmp-epoch_000009-abc").mkdir()
    ck.save_checkpoint(run.path, 10, {}, replay, run.config_hash)
    assert [p.name for p in (run.path / "checkpoints").iterdir()] == ["epoch_000010"]


def test_bad_arguments(run, replay, tmp_path):
    with pytest.raises(ValueError, match="epoch"):
        ck.save_checkpoint(run.path, -1, {}, replay, run.config_hash)
    with pytest.raises(CheckpointError, match="does not exist"):
        ck.save_checkpoint(tmp_path / "nope", 1, {}, replay, run.config_hash)
    with pytest.raises(CheckpointError, match="does not exist"):
        ck.load_checkpoint(tmp_path / "epoch_000001", run.config_hash)
    with pytest.raises(ValueError, match="keep_last"):
        ck.prune_checkpoints(run.path, 0)
