"""Your own environment: a module outside the package registers a Gymnasium env, which trains from the CLI and
from Python, and evaluates, loads and resumes in new processes; the generic collector's paths equal a hand-written
loop's; bad envs are refused with a clear error before a run folder exists."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap

import gymnasium
import numpy as np
import polars as pl
import pytest
import torch
from gymnasium import spaces

import rsd
import rsd.config as C
from rsd import cli
from rsd.envs import EnvError, make_env, register
from rsd.envs.registry import unregister
from rsd.envs.collect import Collector
from tests._tiny_train import tiny_config
from tests._user_code import install_user_module
from tests.test_train_resume import comparable

PLANE = '''
import gymnasium
import numpy as np
from gymnasium import spaces

import rsd.envs


class Plane(gymnasium.Env):
    """A point on a plane, pure numpy: actions in [-2, 2]^2 move it by a tenth of the action."""

    def __init__(self):
        self.observation_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self.action_space = spaces.Box(-2.0, 2.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.p = self.np_random.uniform(-0.1, 0.1, 2)
        return np.array([*self.p, 0.0], np.float32), {}

    def step(self, a):
        self.p = self.p + 0.1 * np.asarray(a, np.float64)
        return np.array([*self.p, 1.0], np.float32), 0.0, False, False, {}


def make_plane():
    return Plane()


def plane_goals(seed):
    """Six goal states (x, y, flag 1 as after a step) and where they lie."""
    xy = np.random.default_rng(seed).uniform(-0.5, 0.5, (6, 2))
    return np.concatenate([xy, np.ones((6, 1))], axis=1), xy


rsd.envs.register("plane", make_plane, coverage=lambda obs, info: obs[:2], cell_size=0.5, skill_dim=2,
                  max_path_length=20, goals=plane_goals, goal_threshold=0.3)
'''

SMALL = ["trajectories_per_epoch=4", "grad_steps_per_epoch=2", "min_buffer_size=40", "batch_size=16",
         "hidden_dim=16", "eval_every=1", "checkpoint_every=1", "torch_threads=1"]


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """``plane_envs.py`` in a folder of its own, importable here and in subprocesses (PYTHONPATH)."""
    yield install_user_module(tmp_path, monkeypatch, "userpkg", "plane_envs", PLANE, subprocesses=True)
    unregister("plane")
    unregister("plane_envs:make_plane")
    sys.modules.pop("plane_envs", None)


def rsd_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "rsd", *map(str, args)], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def test_a_registered_env_trains_from_the_cli_then_evaluates_loads_and_resumes_in_new_processes(user_module, tmp_path):
    out = tmp_path / "runs"
    done = rsd_cli("train", "--env", "plane", "--import", "plane_envs", "--method", "metra", "--steps", 160,
                   "--out", out, "--set", *SMALL, "eval_zero_shot=true", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "zero-shot evaluation skipped" not in done.stdout
    (run,) = out.iterdir()
    assert run.name.startswith("plane__metra__0__")
    stored = json.loads((run / "config.json").read_text())["config"]
    assert (stored["env"], stored["env_import"], stored["max_path_length"], stored["skill_dim"]) == \
        ("plane", "plane_envs", 20, 2)  # the registration's episode length and skill dimension
    metrics = pl.read_parquet(run / "metrics.parquet")
    assert metrics.height == 2 and metrics["eval_cover_coords_authors"].drop_nulls().min() >= 1
    # Zero-shot goal reaching on the registration's goals, at each evaluation, for both METRA variants.
    for variant in ("metra-d", "metra-f"):
        ar = metrics[f"eval_ar_{variant}"].drop_nulls()
        assert ar.len() == 2 and ((ar >= 0) & (ar <= 1)).all()
    done = rsd_cli("eval", run, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    evals = pl.read_parquet(run / "eval.parquet")
    assert evals.filter(pl.col("task") == "cover").height > 0
    goals = evals.filter((pl.col("task") == "goal") & (pl.col("protocol") == "metra-d") & (pl.col("epoch") == 2))
    expected = np.random.default_rng(0).uniform(-0.5, 0.5, (6, 2))  # plane_goals at the evaluation's goal seed
    assert goals.height == 6
    np.testing.assert_allclose(goals.select("goal_x", "goal_y").to_numpy(), expected)
    act = subprocess.run([sys.executable, "-c", textwrap.dedent(f"""
        import numpy as np, rsd
        a = rsd.load({str(run)!r})
        print(a.act(np.zeros(3, np.float32), np.array([1.0, 0.0], np.float32)).shape)""")],
        capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert act.returncode == 0 and act.stdout.strip() == "(2,)", act.stderr[-3000:]
    done = rsd_cli("train", "--resume", run, "--steps", 240, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert pl.read_parquet(run / "metrics.parquet").height == 3


def test_an_installed_package_offers_its_env_through_the_entry_point_group(user_module, tmp_path):
    """A package whose metadata lists ``plane = plane_envs:make_plane`` under ``[rsd.envs]`` (as ``pip install``
    writes it) is enough: no --import, the run folder needs none, and a new process finds the env again."""
    dist = user_module / "plane_envs-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: plane-envs\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[rsd.envs]\nplane = plane_envs:make_plane\n")
    out = tmp_path / "runs"
    done = rsd_cli("train", "--env", "plane", "--method", "metra", "--steps", 160, "--out", out, "--set", *SMALL,
                   cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    (run,) = out.iterdir()
    stored = json.loads((run / "config.json").read_text())["config"]
    assert (stored["env"], stored["env_import"], stored["skill_dim"]) == ("plane", "", 2)  # the module's registration
    done = rsd_cli("eval", run, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    (dist / "entry_points.txt").write_text("[rsd.envs]\nplane = plane_envs:no_such_thing\n")
    sys.modules.pop("plane_envs", None)
    unregister("plane")
    with pytest.raises(EnvError, match="plane.*entry point 'plane_envs:no_such_thing'"):
        rsd.envs.registry.lookup("plane")


def test_a_module_callable_spec_trains_from_python_and_resumes_exactly(user_module, tmp_path):
    def cfg(root, epochs):
        base = tiny_config(root, "rsd", epochs=epochs)
        return dataclasses.replace(base, env="plane_envs:make_plane", skill_dim=2, max_path_length=20,
                                   trajectories_per_epoch=4, total_env_steps=epochs * 80, min_buffer_size=40)

    full = rsd.train(cfg(tmp_path / "a", 4))
    first = rsd.train(cfg(tmp_path / "b", 2))
    assert first.name.startswith("plane_envs-make_plane__rsd__")
    resumed = rsd.train(cfg(tmp_path / "b", 4), resume_dir=first)
    a, b = (comparable(p) for p in (full, resumed))
    assert a.height == b.height == 4 and a["loss_phi"].is_not_null().any()
    assert a.equals(b), f"metrics differ:\n{a}\n{b}"


def test_the_generic_collector_paths_equal_a_hand_written_loop(user_module):
    import plane_envs  # noqa: F401  (registers "plane")

    seeds = [11, 12, 13]
    envs = [make_env("plane", seed=s, max_episode_steps=20) for s in seeds]
    collector = Collector(envs, max_episode_steps=20)
    assert collector.backend == "gym" and (collector.obs_dim, collector.action_dim) == (3, 2)
    gen = torch.Generator().manual_seed(0)
    actions = torch.rand(20, 3, 2, generator=gen) * 2 - 1
    step = iter(range(20))

    def policy(obs, skills, deterministic):
        return actions[next(step)]

    paths = collector.collect(policy, np.zeros((3, 2), np.float32))
    for b, seed in enumerate(seeds):
        env = plane_envs.Plane()
        env.reset(seed=seed)  # make_env's seeding reset
        obs, _ = env.reset()  # the collector's reset continues the stream
        rows, xy = [obs], [obs[:2]]
        for k in range(20):
            obs, *_ = env.step(actions[k, b].numpy().astype(np.float64) * 2.0)  # [-1, 1] -> [-2, 2]
            rows.append(obs)
            xy.append(obs[:2])
        np.testing.assert_array_equal(paths.obs[b], np.stack(rows[:-1]))
        np.testing.assert_array_equal(paths.next_obs[b], np.stack(rows[1:]))
        np.testing.assert_allclose(paths.xy[b], np.stack(xy), rtol=0, atol=1e-7)
    collector.close()


class _Discrete(gymnasium.Env):
    observation_space = spaces.Discrete(3)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        return 0, {}

    def step(self, a):
        return 0, 0.0, False, False, {}


class _Box(gymnasium.Env):
    observation_space = spaces.Box(-1, 1, (2,), np.float32)
    action_space = spaces.Box(-1, 1, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, a):
        return np.zeros(2, np.float32), 0.0, False, False, {}


def _raise():
    raise RuntimeError("no licence server")


@pytest.mark.parametrize(("name", "kwargs", "needle"), [
    ("bad-space", {"make": _Discrete}, "observations must be a 1-D gymnasium.spaces.Box"),
    ("bad-shape", {"make": _Box, "coverage": lambda o, i: np.zeros(3)}, "must return 1 or 2 values"),
    ("bad-nan", {"make": _Box, "coverage": lambda o, i: np.array([np.nan, 0.0])}, "non-finite value"),
    ("bad-make", {"make": _raise}, "making it failed: RuntimeError: no licence server"),
    ("bad-goal-size", {"make": _Box, "goals": lambda seed: (np.zeros((3, 5)), np.zeros((3, 2)))},
     "goals returned states of 5 values; its observations have 2"),
    ("bad-goal-shape", {"make": _Box, "goals": lambda seed: (np.zeros((3, 2)), np.zeros((4, 2)))},
     r"goals must return states \[G, obs\] \(or None\) and coordinates"),
    ("bad-goal-nan", {"make": _Box, "goals": lambda seed: (np.zeros((3, 2)), np.full((3, 2), np.nan))},
     "goals returned a non-finite"),
    ("bad-goal-raise", {"make": _Box, "goals": lambda seed: _raise()}, r"goals\(0\) failed: RuntimeError"),
])
def test_a_bad_env_is_refused_before_a_run_folder_exists(tmp_path, name, kwargs, needle):
    register(name, **kwargs, skill_dim=2)
    try:
        cfg = C.make_config("cpu", "metra", name, out=str(tmp_path / "runs"), eval_zero_shot=True)
        with pytest.raises(C.ConfigError, match=needle) as err:
            rsd.train(cfg)
        assert name in str(err.value)
        assert not (tmp_path / "runs").exists()
    finally:
        unregister(name)


def test_registration_mistakes_are_clear():
    register("twice", _Box)
    try:
        with pytest.raises(EnvError, match="already registered"):
            register("twice", _Box)
    finally:
        unregister("twice")
    with pytest.raises(EnvError, match="built in"):
        register("ant", _Box)
    unregister("ant")  # a built-in env cannot be removed
    assert rsd.envs.lookup("ant").builtin and "ant" in rsd.envs.ENV_NAMES
    with pytest.raises(EnvError, match="cell_size"):
        register("cells", _Box, cell_size=0)
    with pytest.raises(EnvError, match="goals must be callable"):
        register("goals", _Box, goals=[(0.0, 0.0)])
    with pytest.raises(EnvError, match="goal_threshold"):
        register("goals", _Box, goals=lambda seed: None, goal_threshold=-1.0)
    with pytest.raises(C.ConfigError, match="give --set skill_dim=N"):
        register("nodim", _Box)
        try:
            rsd.train(C.make_config("cpu", "metra", "nodim"))
        finally:
            unregister("nodim")


@pytest.mark.parametrize(("env", "needle"), [
    ("no_such_module:make", "cannot import 'make' from 'no_such_module'"),
    ("nowhere", "unknown env 'nowhere'"),
])
def test_the_cli_names_an_env_it_cannot_find_and_exits_2(tmp_path, capsys, env, needle):
    out = tmp_path / "runs"
    code = cli.main(["train", "--env", env, "--method", "metra", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err, err
    assert not out.exists()


def test_a_run_whose_env_module_is_gone_says_which_module(user_module, tmp_path, capsys):
    out = tmp_path / "runs"
    done = rsd_cli("train", "--env", "plane", "--import", "plane_envs", "--method", "metra", "--steps", 80,
                   "--out", out, "--set", *SMALL, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    (run,) = out.iterdir()
    (user_module / "plane_envs.py").unlink()
    env = {**os.environ, "PYTHONPATH": ""}
    done = subprocess.run([sys.executable, "-m", "rsd", "eval", str(run)], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path, env=env)
    assert done.returncode != 0 and "plane_envs" in done.stderr and "Traceback" not in done.stderr, done.stderr


def test_goals_without_states_use_the_start_state_rule_and_need_two_coordinates():
    """``goals(seed) -> (None, coords)``: the mazes' rule (s_g is s_0 with its xy replaced), for any env."""
    register("plane-goals-xy", _Box, skill_dim=2, goals=lambda seed: (None, [[1.0, 2.0], [3.0, 4.0]]))
    register("plane-goals-x", _Box, skill_dim=2, goals=lambda seed: (None, [1.0, 2.0]))
    try:
        states, coords = rsd.envs.lookup("plane-goals-xy").goal_list(0)
        assert states is None and coords.tolist() == [[1.0, 2.0], [3.0, 4.0]]
        with pytest.raises(EnvError, match="need 2 coordinates"):
            rsd.envs.lookup("plane-goals-x").goal_list(0)
    finally:
        unregister("plane-goals-xy")
        unregister("plane-goals-x")
