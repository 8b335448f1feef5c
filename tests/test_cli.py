"""`rsd train` and `rsd config show`: argument handling, exit codes, nothing written on bad input."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rsd import cli
from rsd import config as C
from rsd.storage.runlog import RunDir


@pytest.fixture
def fake_train(monkeypatch):
    """Replace rsd.training.trainer.train with a stub that records its arguments and creates a run folder."""
    calls = []

    def train(cfg, resume_dir=None, restart=False):
        calls.append((cfg, resume_dir))
        if resume_dir is not None:
            return Path(resume_dir)
        return RunDir.create(cfg).path

    import rsd.training.trainer as trainer_mod

    monkeypatch.setattr(trainer_mod, "train", train)
    return calls


def run_main(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


BASE = ["train", "--env", "pointmaze-large", "--method", "rsd"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["train", "--env", "maze", "--method", "rsd"], "valid envs are: pointmaze-large, antmaze-medium"),
        (["train", "--env", "pointmaze-large", "--method", "sac"], "valid methods are: rsd, metra, lsd, diayn, dads"),
        ([*BASE, "--preset", "fast"], "valid presets are: authors, paper, cpu"),
        ([*BASE, "--set", "batchsize=3"], "did you mean batch_size"),
        ([*BASE, "--set", "batch_size=many"], "batch_size must be an integer"),
        ([*BASE, "--set", "lr_phi=quick"], "lr_phi must be a number"),
        ([*BASE, "--set", "lsd_spectral_norm=maybe"], "must be a boolean"),
        ([*BASE, "--set", "kl_mode=exact"], "kl_mode must be one of authors, mc"),
        ([*BASE, "--set", "batch_size=0"], "batch_size must be > 0"),
        ([*BASE, "--set", "batch_size=2000000"], "must not exceed buffer_size"),
        ([*BASE, "--set", "env=ant"], "use --env"),
        ([*BASE, "--set", "preset=paper"], "use --preset"),
        ([*BASE, "--seed", "one"], "seed must be an integer"),
        ([*BASE, "--seed", "-1"], "seed must be >= 0"),
        ([*BASE, "--steps", "10"], "shorter than one epoch"),
        ([*BASE, "--steps", "2e6", "--set", "total_env_steps=3e6"], "given twice"),
        ([*BASE, "--precision", "fp16"], "precision must be one of fp32, bf16"),
        ([*BASE, "--device", "tpu"], "device must be cpu, cuda or cuda:N"),
        (["train", "--method", "rsd"], "--env and --method are required"),
    ],
)
def test_bad_train_arguments_exit_2_and_write_nothing(args, message, tmp_path, capsys, fake_train):
    out_dir = tmp_path / "runs"
    code, out, err = run_main([*args, "--out", str(out_dir)], capsys)
    assert code == 2
    assert message in err
    assert not out_dir.exists()
    assert fake_train == []


def test_cuda_without_gpu_exits_2(tmp_path, capsys, fake_train, monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    code, _, err = run_main([*BASE, "--device", "cuda", "--out", str(tmp_path / "runs")], capsys)
    assert code == 2 and "torch.cuda.is_available() is False" in err
    assert not (tmp_path / "runs").exists() and fake_train == []


def test_tensorboard_missing_exits_2(tmp_path, capsys, fake_train, monkeypatch):
    from rsd.storage import runlog
    monkeypatch.setattr(runlog, "tensorboard_unavailable_reason", lambda: "--tensorboard needs torch.utils.tensorboard")
    code, _, err = run_main([*BASE, "--tensorboard", "--out", str(tmp_path / "runs")], capsys)
    assert code == 2 and "needs torch.utils.tensorboard" in err
    assert not (tmp_path / "runs").exists() and fake_train == []


def test_argparse_errors_exit_2(capsys):
    code, _, err = run_main(["train", "--bogus"], capsys)
    assert code == 2 and "unrecognized arguments" in err


def test_train_builds_the_config_and_prints_the_run_folder(tmp_path, capsys, fake_train):
    code, out, err = run_main(
        [*BASE, "--preset", "paper", "--seed", "3", "--steps", "1e6", "--precision", "bf16",
         "--out", str(tmp_path), "--set", "batch_size=512", "kl_mode=mc", "--set", "lsd_spectral_norm=0"],
        capsys,
    )
    assert code == 0, err
    ((cfg, resume_dir),) = fake_train
    assert resume_dir is None
    assert (cfg.preset, cfg.seed, cfg.total_env_steps, cfg.precision) == ("paper", 3, 1_000_000, "bf16")
    assert (cfg.batch_size, cfg.kl_mode, cfg.lsd_spectral_norm) == (512, "mc", False)
    assert cfg.gen_kl_weight == 5.0 and cfg.skill_dim == 2  # paper preset, resolved auto value
    assert out.startswith("run folder: ")
    run_dir = Path(out.strip().removeprefix("run folder: "))
    assert run_dir.parent == tmp_path and (run_dir / "config.json").is_file()


def test_default_preset_is_cpu(tmp_path, capsys, fake_train):
    assert run_main([*BASE, "--out", str(tmp_path)], capsys)[0] == 0
    assert fake_train[0][0].preset == "cpu" and fake_train[0][0].hidden_dim == 256


# ---------------------------------------------------------------- resume


@pytest.fixture
def existing_run(tmp_path):
    cfg = C.make_config("cpu", "metra", "pointmaze-large", seed=5, out=str(tmp_path / "runs"))
    return RunDir.create(cfg)


def test_resume_uses_the_stored_config(existing_run, capsys, fake_train):
    code, out, err = run_main(
        ["train", "--resume", str(existing_run.path), "--steps", "2e6", "--device", "cpu",
         "--set", "checkpoint_every=7", "--env", "pointmaze-large", "--seed", "5"],
        capsys,
    )
    assert code == 0, err
    ((cfg, resume_dir),) = fake_train
    assert resume_dir == existing_run.path
    assert cfg.method == "metra" and cfg.seed == 5 and cfg.dual_lambda_init == 30.0
    assert cfg.total_env_steps == 2_000_000 and cfg.checkpoint_every == 7
    assert C.config_hash(cfg) == existing_run.config_hash
    assert out.strip() == f"run folder: {existing_run.path}"


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        (["--method", "rsd"], "method"),
        (["--env", "antmaze-large"], "env"),
        (["--preset", "authors"], "preset"),
        (["--seed", "6"], "seed"),
        (["--precision", "bf16"], "precision"),
        (["--set", "batch_size=512"], "batch_size"),
    ],
)
def test_resume_refuses_config_changes(existing_run, extra, field, capsys, fake_train):
    code, _, err = run_main(["train", "--resume", str(existing_run.path), *extra], capsys)
    assert code == 2
    assert f"resumed run's {field}" in err and "only --steps, --device, --tensorboard, --out" in err
    assert fake_train == []


def test_resume_accepts_auto_value_equal_to_stored(existing_run, capsys, fake_train):
    assert run_main(["train", "--resume", str(existing_run.path), "--set", "skill_dim=auto"], capsys)[0] == 0


def test_resume_of_a_non_run_folder_exits_2(tmp_path, capsys, fake_train):
    code, _, err = run_main(["train", "--resume", str(tmp_path)], capsys)
    assert code == 2 and "config.json" in err and fake_train == []
    code, _, err = run_main(["train", "--resume", str(tmp_path / "nope")], capsys)
    assert code == 2 and "does not exist" in err


def test_resume_of_an_edited_config_exits_2(existing_run, capsys, fake_train):
    path = existing_run.config_path
    data = json.loads(path.read_text())
    data["config"]["batch_size"] = 128
    path.write_text(json.dumps(data))
    code, _, err = run_main(["train", "--resume", str(existing_run.path)], capsys)
    assert code == 2 and "was edited" in err


# ---------------------------------------------------------------- config show and help


def test_config_show_prints_resolved_values_and_docs(capsys):
    code, out, _ = run_main(["config", "show", "--preset", "authors", "--method", "metra", "--env", "antmaze-large"], capsys)
    assert code == 0
    for name in C.FIELD_NAMES:
        assert name in out and C.FIELD_DOCS[name] in out
    # the names are padded to the longest field name, so match any run of spaces
    assert re.search(r"^dual_lambda_init +=  ?30\.0 ", out, re.M)
    assert re.search(r"^skill_dim +=  ?4 ", out, re.M)
    assert re.search(r"^hidden_dim +=  ?1024 ", out, re.M)


def test_config_show_json(capsys):
    code, out, _ = run_main(["config", "show", "--preset", "cpu", "--method", "rsd", "--json", "--set", "seed=9"], capsys)
    assert code == 0
    data = json.loads(out)
    assert data["seed"] == 9 and data["hidden_dim"] == 256 and data["grad_clip_norm"] == 3.0
    assert C.from_dict(data) == C.resolve(C.make_config("cpu", "rsd", "pointmaze-large", seed=9))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["config", "show", "--preset", "fast"], "valid presets are"),
        (["config", "show", "--method", "x"], "valid methods are"),
        (["config", "show", "--env", "x"], "valid envs are"),
        (["config", "show", "--set", "foo=1"], "unknown config key"),
        (["config"], "needs an action"),
    ],
)
def test_config_show_errors(args, message, capsys):
    code, _, err = run_main(args, capsys)
    assert code == 2 and message in err


def test_train_help_lists_every_field_with_doc_and_default():
    proc = subprocess.run([sys.executable, "-m", "rsd", "train", "--help"], capture_output=True, text=True, check=True)
    for name in C.FIELD_NAMES:
        assert f"  {name} = " in proc.stdout, name
        assert C.FIELD_DOCS[name] in proc.stdout.replace("\n", "\n"), name
    assert "batch_size = 256  [int]  (authors: 1024, paper: 1024)" in proc.stdout


def test_subprocess_bad_input_exits_2(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "rsd", "train", "--env", "nowhere", "--method", "rsd", "--out", str(tmp_path / "r")],
        capture_output=True, text=True,
    )
    assert proc.returncode == 2
    assert "valid envs are" in proc.stderr and not (tmp_path / "r").exists()


def test_version_and_smoke_still_registered(capsys):
    assert run_main(["version"], capsys)[1].startswith("rsd ")
    parser = cli.build_parser()
    assert parser.parse_args(["smoke", "--seed", "2"]).seed == 2
