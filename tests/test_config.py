"""TrainConfig: presets, auto values, validation, typed overrides, hashing, (de)serialisation."""

import dataclasses
import hashlib
import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rsd import config as C
from rsd.config import ConfigError, TrainConfig

DESIGN_FIELDS = {
    # name: (type, default) exactly as in the training design
    "env": (str, "pointmaze-large"), "method": (str, "rsd"), "preset": (str, "cpu"), "seed": (int, 0),
    "device": (str, "cpu"), "precision": (str, "fp32"), "bf16_representation": (bool, False),
    "bf16_paired_phi": (bool, True),
    "out": (str, "runs"), "tensorboard": (bool, False),
    "torch_threads": (int, 0), "compile_mode": (str, ""), "eval_protocols": (str, "authors"), "eval_zero_shot": (bool, False),
    "eval_success_rule": (str, "early-stop"), "eval_pictures": (bool, False),
    "max_path_length": (int, 300), "trajectories_per_epoch": (int, 16),
    "grad_steps_per_epoch": (int, 150), "batch_size": (int, 1024), "buffer_size": (int, 3_000_000),
    "min_buffer_size": (int, 10_000), "hidden_dim": (int, 1024), "hidden_layers": (int, 2), "skill_dim": (int, None), "skill_type": (str, "continuous"),
    "obs_type": (str, "state"), "frame_stack": (int, 3), "kitchen_control": (str, ""), "env_import": (str, ""),
    "lr_policy": (float, 1e-4), "lr_q": (float, 1e-4), "lr_alpha": (float, 1e-4), "lr_phi": (float, None),
    "lr_dual": (float, 1e-4), "gamma": (float, 0.99), "tau": (float, 0.005), "alpha_init": (float, 0.01),
    "target_entropy_coef": (float, 1.0), "grad_clip_norm": (float, None), "dual_lambda_init": (float, None),
    "dual_slack": (float, 1e-3), "repr_max_step": (int, 300), "repr_step_scale": (float, 1.0), "centring_weight": (float, 1.0),
    "repr_direction": (str, "goal"),
    "gen_lr": (float, 3e-2), "gen_steps": (int, 100), "gen_init_std": (float, 0.3), "gen_std_min": (float, 0.1),
    "gen_std_max": (float, 0.5), "gen_grad_clip": (float, 3.0), "gen_value_samples": (int, 3),
    "gen_kl_weight": (float, 10.0), "gen_conf_weight": (float, 3.0), "population_size": (int, 20),
    "stage_repeat": (int, 3), "dedup_threshold": (float, 0.1), "min_weight_factor": (float, 0.1),
    "kl_mode": (str, "authors"), "confidence_mode": (str, "chunked"), "stage_rule": (str, "authors"),
    "fixed_stage_epochs": (int, 50), "explore_type": (str, "generator"),
    "explore_uniform_fraction": (float, 0.0), "gen_regret_weight": (float, 1.0), "dads_alt_skills": (int, 100),
    "lsd_spectral_norm": (bool, True), "baseline_settings": (str, "shared"),
}
RUN_LENGTH_FIELDS = {"total_env_steps", "checkpoint_every", "eval_every"}


def test_fields_match_the_design():
    assert set(C.FIELD_NAMES) == set(DESIGN_FIELDS) | RUN_LENGTH_FIELDS
    cfg = TrainConfig()
    for name, (typ, default) in DESIGN_FIELDS.items():
        assert C.FIELD_TYPES[name] is typ, name
        assert getattr(cfg, name) == default, name
        assert default is None or type(getattr(cfg, name)) is typ, name
    # "auto" is None, for exactly the fields whose design default is auto
    assert {n for n, (_, default) in DESIGN_FIELDS.items() if default is None} == C.AUTO_FIELDS


def test_auto_is_spelled_auto_and_old_numeric_markers_still_read():
    assert C.parse_value("lr_phi", "auto") is None and C.parse_value("skill_dim", "AUTO") is None
    with pytest.raises(ConfigError, match="must be a number"):
        C.parse_value("gamma", "auto")  # a field without an auto value
    # 0 is a value, not auto: off for the clip, refused for a learning rate
    assert C.resolve(C.apply_overrides(C.make_config("cpu", "rsd"), ["grad_clip_norm=0"])).grad_clip_norm == 0.0
    for item, message in (("lr_phi=0", "lr_phi must be > 0"), ("grad_clip_norm=-1", "grad_clip_norm must be >= 0"),
                          ("skill_dim=0", "skill_dim must be > 0"), ("dual_lambda_init=0", "dual_lambda_init must be > 0")):
        with pytest.raises(ConfigError, match=message):
            C.validate(C.apply_overrides(C.make_config("cpu", "rsd"), [item]))
    # A config stored when auto was written 0 / -1 reads as auto, with the hash it had then.
    new = C.make_config("cpu", "metra", "antmaze-medium", seed=3)
    old = C.to_dict(new) | {"skill_dim": 0, "lr_phi": 0.0, "grad_clip_norm": -1.0, "dual_lambda_init": 0.0}
    back = C.from_dict(json.loads(json.dumps(old)))
    assert back == new and all(getattr(back, n) is None for n in C.AUTO_FIELDS)
    # The hashes the code computed when auto was written 0 / -1 (rsd.config.config_hash at that time):
    written_then = {("cpu", "metra", "antmaze-medium"): "58f3be72b06cc8c06e4f29b24437095f6370433c573ec93ce1ef04b49e034b89",
                    ("cpu", "rsd", "pointmaze-large"): "94c8dec0b9d8a5f3a5e9befc62a045f47ea2d801f6bde2e7d8ef83a2d7d3ef01",
                    ("authors", "lsd", "ant"): "da777f3e528c16215055ba930546fff7fdb43bc4b2555de19eac39f54c40d510"}
    for (preset, method, env), digest in written_then.items():
        cfg = C.make_config(preset, method, env, seed=3)
        assert C.config_hash(cfg) == C.config_hash(C.resolve(cfg)) == digest
    assert C.config_hash(back) == written_then[("cpu", "metra", "antmaze-medium")]
    # None round-trips through JSON as null; a boolean is never read as a marker
    assert C.from_dict(json.loads(json.dumps(C.to_dict(new)))) == new
    with pytest.raises(ConfigError, match="lr_phi must be a number or None"):
        C.from_dict(C.to_dict(new) | {"lr_phi": False})


def test_every_field_has_a_doc():
    for name in C.FIELD_NAMES:
        assert len(C.FIELD_DOCS[name]) > 10, name
    # the settings taken from the authors' code cite their section of docs/reference.md
    for name in ("batch_size", "lr_phi", "gen_kl_weight", "kl_mode", "dads_alt_skills"):
        assert "docs/reference.md §" in C.FIELD_DOCS[name]


def test_presets_differ_where_documented():
    authors = C.make_config("authors", "rsd", "antmaze-large")
    paper = C.make_config("paper", "rsd", "antmaze-large")
    cpu = C.make_config("cpu", "rsd", "antmaze-large")
    assert C.diff_configs(authors, paper) == {
        "preset": ("authors", "paper"),
        "gen_kl_weight": (10.0, 5.0),
        "gen_conf_weight": (3.0, 1.0),
        "population_size": (20, 15),
    }
    assert C.diff_configs(authors, cpu) == {
        "preset": ("authors", "cpu"),
        "hidden_dim": (1024, 256),
        "batch_size": (1024, 256),
        "buffer_size": (3_000_000, 1_000_000),
        "total_env_steps": (96_000_000, 1_152_000),
        "checkpoint_every": (100, 20),
        "eval_every": (500, 50),
        "gen_kl_weight": (10.0, 5.0),
        "gen_conf_weight": (3.0, 1.0),
        "population_size": (20, 15),
    }
    assert C.resolve(authors).lr_phi == 1e-3 and authors.buffer_size == 3_000_000  # docs/reference.md §14 / §15.1


def test_paper_preset_pointmaze_skill_dim_is_two():
    assert C.resolve(C.make_config("paper", "rsd", "pointmaze-large")).skill_dim == 2


def test_cpu_preset_runs_about_ten_minutes_at_2_5_s_per_epoch():
    cfg = C.make_config("cpu", "rsd", "pointmaze-large")
    epochs = cfg.total_env_steps / (cfg.max_path_length * cfg.trajectories_per_epoch)
    assert epochs * 2.5 == pytest.approx(600, rel=0.05)


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="authors, paper, cpu"):
        C.make_config("fast", "rsd", "pointmaze-large")


@pytest.mark.parametrize(
    ("env", "method", "skill_dim", "clip", "lam"),
    [
        ("pointmaze-large", "rsd", 2, 3.0, 20.0),
        ("antmaze-large", "rsd", 4, 3.0, 20.0),
        ("antmaze-medium", "metra", 4, 0.0, 30.0),
        ("ant", "lsd", 4, 0.0, 20.0),
        ("pointmaze-large", "diayn", 2, 0.0, 20.0),
        ("pointmaze-large", "dads", 2, 0.0, 20.0),
    ],
)
def test_resolve_fills_auto_values(env, method, skill_dim, clip, lam):
    cfg = C.resolve(C.make_config("authors", method, env))
    assert (cfg.skill_dim, cfg.grad_clip_norm, cfg.dual_lambda_init) == (skill_dim, clip, lam)
    assert C.resolve(cfg) == cfg


def test_resolve_keeps_explicit_values():
    cfg = C.resolve(C.make_config("cpu", "rsd", "pointmaze-large", skill_dim=5, grad_clip_norm=0.0, dual_lambda_init=7))
    assert (cfg.skill_dim, cfg.grad_clip_norm, cfg.dual_lambda_init) == (5, 0.0, 7.0)


def test_every_preset_method_env_validates():
    for preset in C.PRESETS:
        for method in C.METHODS:
            for env in C.ENV_NAMES:
                if (method, env) == ("dads", "kitchen"):  # discrete skills by default there; DADS has none
                    continue
                cfg = C.make_config(preset, method, env)
                if cfg.obs_type == "pixels" and method == "lsd":  # the authors' and paper's kitchen: pixels
                    with pytest.raises(ConfigError, match="not implemented for lsd"):
                        C.validate(cfg)
                    continue
                need = C.memory_estimate(C.resolve(cfg))["buffer_size"]
                memory = C.physical_memory()
                if memory is not None and need > memory:
                    # 1e5 pixel transitions as float32 (27.5 GiB) fit a GPU machine, not every laptop: the
                    # refusal must say so rather than fail later.
                    assert cfg.obs_type == "pixels", (preset, method, env)
                    with pytest.raises(ConfigError, match="more than this machine's memory"):
                        C.validate(cfg)
                    continue
                C.validate(cfg)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"method": "sac"}, "valid methods are: rsd, metra, lsd, diayn, dads"),
        ({"env": "maze"}, "valid envs are: pointmaze-large"),
        ({"preset": "x"}, "valid presets are: authors, paper, cpu"),
        ({"precision": "fp16"}, "precision must be one of fp32, bf16"),
        ({"kl_mode": "exact"}, "kl_mode must be one of authors, mc"),
        ({"confidence_mode": "max"}, "confidence_mode must be one of chunked, global"),
        ({"stage_rule": "x"}, "stage_rule must be one of authors, fixed"),
        ({"explore_type": "random"}, "explore_type must be one of generator, uniform"),
        ({"batch_size": 0}, "batch_size must be > 0"),
        ({"hidden_dim": -3}, "hidden_dim must be > 0"),
        ({"lr_phi": -1e-3}, "lr_phi must be > 0"),
        ({"repr_step_scale": 0.0}, "repr_step_scale must be > 0"),
        ({"baseline_settings": "theirs"}, "baseline_settings must be one of shared, own"),
        ({"skill_type": "onehot"}, "skill_type must be one of continuous, discrete"),
        ({"skill_type": "discrete", "method": "dads"}, "not defined for dads"),
        ({"skill_type": "discrete", "skill_dim": 1}, "needs skill_dim >= 2"),
        ({"obs_type": "rgb"}, "obs_type must be one of state, pixels"),
        ({"obs_type": "pixels"}, "available on kitchen only"),
        ({"obs_type": "pixels", "env": "kitchen", "method": "lsd"}, "not implemented for lsd"),
        ({"obs_type": "pixels", "env": "kitchen", "method": "dads", "skill_type": "continuous"},
         "not implemented for dads"),
        ({"frame_stack": 0}, "frame_stack must be > 0"),
        ({"seed": -1}, "seed must be >= 0"),
        ({"eval_every": -1}, "eval_every must be >= 0"),
        ({"gamma": 1.0}, r"gamma must be in \[0, 1\)"),
        ({"tau": 0.0}, r"tau must be in \(0, 1\]"),
        ({"min_weight_factor": 1.5}, "min_weight_factor"),
        ({"gen_std_min": 0.6}, "gen_std_min <= gen_std_max"),
        ({"gen_init_std": 0.05}, "gen_init_std"),
        ({"batch_size": 2000, "buffer_size": 1000, "min_buffer_size": 500}, "must not exceed buffer_size"),
        ({"min_buffer_size": 2_000_000}, "training would never start"),
        ({"total_env_steps": 100}, "shorter than one epoch"),
        ({"lr_q": float("nan")}, "lr_q must be a finite number"),
        ({"grad_clip_norm": -2.0}, "grad_clip_norm must be >= 0"),
        ({"device": "tpu"}, "device must be cpu, cuda or cuda:N"),
        ({"out": " "}, "out must be a non-empty"),
        ({"batch_size": 3.0}, "batch_size must be an integer"),
        ({"lsd_spectral_norm": 1}, "lsd_spectral_norm must be a boolean"),
        ({"seed": True}, "seed must be an integer"),
    ],
)
def test_validate_rejects(changes, message):
    cfg = dataclasses.replace(C.make_config("cpu", "rsd", "pointmaze-large"), **changes)
    with pytest.raises(ConfigError, match=message):
        C.validate(cfg)


def test_cuda_refused_without_a_gpu(monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    cfg = C.make_config("cpu", "rsd", "pointmaze-large", device="cuda")
    with pytest.raises(ConfigError, match="is_available"):
        C.validate(cfg)


def test_config_lists_exactly_the_registered_envs():
    import rsd.envs

    assert rsd.envs.ENV_NAMES == C.ENV_NAMES


# ---------------------------------------------------------------- overrides


def test_overrides_are_typed():
    cfg = C.apply_overrides(
        C.make_config("cpu", "rsd", "pointmaze-large"),
        ["batch_size=512", "buffer_size=2e6", "lr_phi=3e-4", "lsd_spectral_norm=false", "kl_mode=mc",
         "tensorboard=1", "gamma=1", "min_buffer_size=5_000"],
    )
    assert cfg.batch_size == 512 and type(cfg.batch_size) is int
    assert cfg.buffer_size == 2_000_000 and type(cfg.buffer_size) is int
    assert cfg.lr_phi == 3e-4
    assert cfg.lsd_spectral_norm is False and cfg.tensorboard is True
    assert cfg.kl_mode == "mc"
    assert cfg.gamma == 1.0 and type(cfg.gamma) is float
    assert cfg.min_buffer_size == 5000


@pytest.mark.parametrize("text", ["true", "True", "1", "yes"])
def test_bool_true_spellings(text):
    assert C.parse_value("tensorboard", text) is True


@pytest.mark.parametrize("text", ["false", "FALSE", "0", "no"])
def test_bool_false_spellings(text):
    assert C.parse_value("tensorboard", text) is False


@pytest.mark.parametrize(
    ("item", "message"),
    [
        ("batch_size=2.5", "batch_size must be an integer"),
        ("batch_size=big", "batch_size must be an integer"),
        ("lr_q=fast", "lr_q must be a number"),
        ("lsd_spectral_norm=2", "must be a boolean"),
        ("batch_sise=3", "did you mean batch_size"),
        ("zzzz=3", "rsd config show"),
        ("batch_size", "not of the form key=value"),
        ("=3", "not of the form key=value"),
        ("preset=paper", "use --preset"),
    ],
)
def test_bad_overrides(item, message):
    with pytest.raises(ConfigError, match=message):
        C.apply_overrides(TrainConfig(), [item])


def test_later_override_wins():
    assert C.apply_overrides(TrainConfig(), ["seed=1", "seed=2"]).seed == 2


def test_make_config_rejects_unknown_and_mistyped_keywords():
    with pytest.raises(ConfigError, match="did you mean hidden_dim"):
        C.make_config("cpu", "rsd", "pointmaze-large", hiden_dim=3)
    with pytest.raises(ConfigError, match="hidden_dim must be an integer"):
        C.make_config("cpu", "rsd", "pointmaze-large", hidden_dim="3")


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=0, max_value=10**12))
def test_int_override_round_trip(n):
    assert C.apply_overrides(TrainConfig(), [f"seed={n}"]).seed == n


@settings(max_examples=60, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_float_override_round_trip(x):
    assert C.apply_overrides(TrainConfig(), [f"tau={x!r}"]).tau == x


# ---------------------------------------------------------------- hash and (de)serialisation


def test_config_hash_is_stable():
    a = C.make_config("cpu", "rsd", "pointmaze-large")
    assert C.config_hash(a) == C.config_hash(C.make_config("cpu", "rsd", "pointmaze-large"))
    # auto and explicit values hash alike
    assert C.config_hash(a) == C.config_hash(C.resolve(a))
    assert len(C.config_hash(a)) == 64


def test_config_hash_ignores_resume_mutable_fields():
    a = C.make_config("cpu", "rsd", "pointmaze-large")
    b = dataclasses.replace(
        a, total_env_steps=10**7, out="elsewhere", device="cuda", tensorboard=True, checkpoint_every=1, eval_every=0,
        torch_threads=2,
    )
    assert C.config_hash(a) == C.config_hash(b)


@pytest.mark.parametrize("name", C.hashed_fields())
def test_config_hash_sees_every_other_field(name):
    # the bf16-only switches are seen in a bf16 run (test_bf16_switches_do_not_change_an_fp32_hash)
    a = C.resolve(C.make_config("cpu", "rsd", "pointmaze-large", precision="bf16"))
    value = getattr(a, name)
    if isinstance(value, bool):
        new = not value
    elif isinstance(value, (int, float)):
        new = value + 1
    else:
        new = value + "x"
    assert C.config_hash(a) != C.config_hash(dataclasses.replace(a, **{name: new}))


def test_a_field_added_later_keeps_old_run_folders_as_they_were():
    """A config.json written before `bf16_paired_phi` existed is read with its legacy value (false: φ in fp32,
    what such a run did) and keeps its hash, so its checkpoints resume; a new run's value enters the hash."""
    new = C.resolve(C.make_config("cpu", "rsd", "pointmaze-large", precision="bf16"))
    assert new.bf16_paired_phi is True
    old_folder = {k: v for k, v in C.to_dict(new).items() if k not in C.LEGACY_VALUES}
    old = C.from_dict(old_folder)
    assert old.bf16_paired_phi is False
    payload = {n: getattr(old, n) for n in C.hashed_fields() if n not in C.LEGACY_VALUES}
    assert C.config_hash(old) == hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()
    assert C.config_hash(new) != C.config_hash(old)


def test_bf16_switches_do_not_change_an_fp32_hash():
    fp32 = C.resolve(C.make_config("cpu", "rsd", "pointmaze-large"))
    for change in ({"bf16_representation": True}, {"bf16_paired_phi": False}):
        assert C.config_hash(dataclasses.replace(fp32, **change)) == C.config_hash(fp32), change
    # an fp32 run hashes as every fp32 run folder written before the bf16 switches' defaults settled
    old = {n: getattr(fp32, n) for n in C.hashed_fields() if n not in C.LEGACY_VALUES}
    old["bf16_representation"] = False
    assert C.config_hash(fp32) == hashlib.sha256(json.dumps(old, sort_keys=True).encode()).hexdigest()


def test_dict_round_trip_through_json():
    cfg = C.resolve(C.make_config("paper", "metra", "antmaze-medium", seed=4))
    data = json.loads(json.dumps(C.to_dict(cfg)))
    assert C.from_dict(data) == cfg
    assert list(data) == list(C.FIELD_NAMES)


def test_from_dict_errors():
    with pytest.raises(ConfigError, match="unknown config key"):
        C.from_dict({"nope": 1})
    with pytest.raises(ConfigError, match="seed must be an integer"):
        C.from_dict({"seed": "1"})
    # a missing key (config older than the field) takes the default
    assert C.from_dict({"seed": 3}).lsd_spectral_norm is True


def test_from_dict_converts_int_for_float_fields():
    cfg = C.from_dict({"gamma": 1})
    assert type(cfg.gamma) is float


def test_format_config_and_describe_fields_contain_every_field_and_doc():
    listing = C.format_config(C.resolve(TrainConfig()))
    described = C.describe_fields()
    for name in C.FIELD_NAMES:
        assert name in listing and C.FIELD_DOCS[name] in listing
        assert f"  {name} = " in described and C.FIELD_DOCS[name] in described
    assert "hidden_dim = 256  [int]  (authors: 1024, paper: 1024)" in described


def test_docs_config_md_covers_every_field():
    doc = Path(__file__).resolve().parents[1] / "docs" / "config.md"
    text = doc.read_text()
    for name in C.FIELD_NAMES:
        assert f"`{name}`" in text, name


def test_the_kitchen_takes_metras_kitchen_recipe_under_every_preset():
    for preset in C.PRESETS:
        cfg = C.resolve(C.make_config(preset, "rsd", "kitchen"))
        assert (cfg.max_path_length, cfg.trajectories_per_epoch, cfg.grad_steps_per_epoch) == (50, 8, 100)
        assert (cfg.batch_size, cfg.buffer_size, cfg.skill_type, cfg.skill_dim) == (256, 100_000, "discrete", 24)
        assert cfg.total_env_steps == 400_000 and cfg.eval_every * 50 * 8 == 50_000
        assert cfg.lr_alpha == 0.0  # METRA's fixed α (--sac_lr_a -1)
    assert C.make_config("cpu", "rsd", "kitchen").hidden_dim == 256
    assert C.make_config("paper", "rsd", "kitchen").hidden_dim == 1024
    # overrides still win, and other envs are untouched
    assert C.make_config("cpu", "metra", "kitchen", skill_type="continuous").skill_type == "continuous"
    assert C.make_config("cpu", "rsd", "pointmaze-large").max_path_length == 300
    with pytest.raises(ConfigError, match="not defined for dads"):
        C.validate(C.resolve(C.make_config("cpu", "dads", "kitchen")))


def test_the_kitchen_sees_pixels_under_the_authors_and_paper_presets_and_the_state_under_cpu():
    assert C.make_config("authors", "metra", "kitchen").obs_type == "pixels"
    assert C.make_config("paper", "rsd", "kitchen").obs_type == "pixels"
    assert C.make_config("cpu", "rsd", "kitchen").obs_type == "state"
    assert C.make_config("paper", "rsd", "pointmaze-large").obs_type == "state"
    assert C.make_config("paper", "rsd", "kitchen", obs_type="state").obs_type == "state"


def test_the_config_copies_of_the_env_lists_match_the_envs():
    import rsd.envs as E
    from rsd.nets import cnn_features

    assert C.PIXEL_ENVS == E.PIXEL_ENVS and C.OBS_TYPES == E.OBS_TYPES
    assert C.PIXEL_FEATURES == cnn_features(64, 64) == 1536


def test_a_config_written_before_obs_type_existed_reads_as_state_and_keeps_its_hash():
    cfg = C.resolve(C.make_config("cpu", "rsd", "kitchen"))
    data = C.to_dict(cfg)
    old = {k: v for k, v in data.items() if k not in ("obs_type", "frame_stack")}
    assert C.from_dict(old).obs_type == "state"
    assert C.config_hash(C.from_dict(old)) == C.config_hash(cfg)
    assert C.config_hash(dataclasses.replace(cfg, obs_type="pixels")) != C.config_hash(cfg)
