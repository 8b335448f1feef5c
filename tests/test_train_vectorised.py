"""Seeds trained together in one process (rsd.training.vectorised): each seed is the run it would be alone.

* One stacked gradient step, from the state each seed's single run has at that point, gives every seed the
  losses, parameters and optimiser moments of that single run's step, to a tolerance argued from fp32
  rounding (a batched product sums in another order). Over several epochs those rounding differences are
  amplified by training (the collected paths depend on the policy), by an amount that depends on the CPU's
  BLAS kernels, so the multi-epoch check compares what is exact by construction: the columns logged, the
  counters, and the epochs before the first update.
* A seed's random streams do not depend on the seeds beside it: what it collects is bit-identical alone
  and among others, and its whole training is bit-identical among other seeds of the same number.
* A group killed after a checkpoint resumes every seed exactly; seeds resumed from different epochs catch
  up and finish.
* A seed whose loss goes NaN stops alone; the others finish.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from rsd.config import ConfigError
from rsd.methods.metra import METRA
from rsd.storage.checkpoint import list_checkpoints, load_checkpoint
from rsd.storage.runlog import RunDir, read_metrics
from rsd.training.trainer import TrainingDiverged, train
from rsd.training.vectorised import (
    StackedMethod,
    StackedSAC,
    check_group,
    train_group,
    train_seeds,
)
from tests._tiny_train import tiny_config

METHODS = ("rsd", "metra", "lsd", "diayn", "dads")
COMPARED = ("loss_phi", "loss_lambda", "loss_q", "loss_pi", "loss_alpha", "alpha", "q_mean", "reward_mean",
            "train_cover_coords", "env_steps", "grad_steps")


def _seeds(cfg, seeds, out):
    return [dataclasses.replace(cfg, seed=s, out=str(out)) for s in seeds]


def _columns(run_dir):
    frame = read_metrics(run_dir)
    return {c: frame[c].to_list() for c in frame.columns}


#: The tolerance of one stacked step against the single runs' steps, relative to the largest magnitude of each
#: compared quantity (a loss, a parameter tensor, an Adam moment). The two compute the same expressions from the
#: same inputs; only the order of the sums inside a batched product (``baddbmm`` against ``addmm``) and of a
#: mean over the batch differ, which alone gives relative differences of ~1e-7 (fp32's 2⁻²⁴ times the square
#: root of the ≤ 64 terms of a sum here). The first Adam step then amplifies them where a gradient element is
#: near Adam's ε: it moves each weight by lr·g/(|g|+ε), nearly lr·sign(g), so a weight whose gradient is a
#: rounding error away from 0 can move by up to ~lr·|Δg|/ε, and the updated φ, the rewards it gives and the
#: critic's moments follow. Measured (largest difference over every metric, parameter and Adam moment of the
#: five methods, seeds 3 and 5): 1.9e-5 (RSD's reward_mean and critic moments) on an AMD EPYC; other CPUs' kernels
#: order the sums differently, so the bound is 50× that. It is still far below what a wrong stacked update gives:
#: another seed's step differs by O(1) of the scale, which the test checks as well.
STEP_TOL = 1e-3


def _ready_trainer(cfg):
    """A seed's trainer after its first epoch's collection (its buffer ready)."""
    from rsd.training.timing import PartTimes
    from rsd.training.trainer import EPOCH_PARTS, open_trainer

    t = open_trainer(cfg, RunDir.create(cfg), resume=False, restart=False)
    t.collect_epoch(PartTimes(EPOCH_PARTS))
    assert t.buffer_ready
    return t


def _single_step(t) -> dict[str, float]:
    """One gradient step exactly as a single run (a group of one) takes it (from torch's global stream, as a run does)."""
    from rsd.batch import Batch

    batch = Batch.from_numpy(t.buffer.sample(t.cfg.batch_size), t.device)
    m = t.method.update_representation(batch)
    rewards = t.method.rewards(batch)
    m.update(t.agent.update(batch, rewards))
    return m


def _tensors(tree, prefix=""):
    """Every tensor and number in a nested state dict, by its path."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _tensors(v, f"{prefix}/{k}")
    elif isinstance(tree, (list, tuple)):
        for k, v in enumerate(tree):
            yield from _tensors(v, f"{prefix}/{k}")
    elif isinstance(tree, torch.Tensor):
        yield prefix, tree.detach().double().cpu().numpy()
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        yield prefix, np.float64(tree)


def _difference(actual, desired) -> float:
    """The largest elementwise difference relative to the largest magnitude of ``desired``."""
    scale = max(float(np.max(np.abs(desired), initial=0.0)), 1e-30)
    return float(np.max(np.abs(np.asarray(actual) - desired), initial=0.0)) / scale


def _close(actual, desired, what):
    assert _difference(actual, desired) <= STEP_TOL, (what, _difference(actual, desired))


@pytest.mark.parametrize("method", [*METHODS, "diayn-discrete", "metra-discrete"])
def test_one_stacked_step_is_each_seeds_single_step(tmp_path, method):
    method, _, skills = method.partition("-")
    cfg = tiny_config(tmp_path, method, epochs=2, grad_steps_per_epoch=1, skill_type=skills or "continuous")
    from rsd.training.timing import PartTimes
    from rsd.training.trainer import EPOCH_PARTS
    from rsd.training.vectorised import SeedGroup, SeedStream

    singles, single_metrics = [], []
    for c in check_group(_seeds(cfg, (3, 5), tmp_path / "single")):  # one after the other, as single runs
        singles.append(_ready_trainer(c))
        single_metrics.append(_single_step(singles[-1]))
    group_trainers, streams = [], []
    for c in check_group(_seeds(cfg, (3, 5), tmp_path / "together")):
        with torch.random.fork_rng(devices=[]):
            group_trainers.append(_ready_trainer(c))
            streams.append(SeedStream(group_trainers[-1].device))  # the seed's stream after its collection
    group = SeedGroup(group_trainers, streams)
    sums = group.gradient_phase((0, 1), PartTimes(EPOCH_PARTS))
    assert not group.failed
    for k, (alone, together) in enumerate(zip(singles, group_trainers, strict=True)):
        assert set(sums[k]) == set(single_metrics[k])
        for name, value in single_metrics[k].items():
            _close(sums[k][name], value, f"{method} seed {k} {name}")
        for part in ("method", "agent"):
            a = dict(_tensors(getattr(alone, part).state_dict()))
            b = dict(_tensors(getattr(together, part).state_dict()))
            assert set(a) == set(b), part
            for name in a:
                _close(b[name], a[name], f"{method} seed {k} {part}{name}")
    # The check can fail: seed 3's single step against seed 5's stacked one is far outside the tolerance.
    other = dict(_tensors(group_trainers[1].agent.state_dict()))
    mine = dict(_tensors(singles[0].agent.state_dict()))
    assert max(_difference(other[n], mine[n]) for n in mine) > 100 * STEP_TOL  # > 0.1 of the scale
    for t in (*singles, *group_trainers):
        t.collector.close()


@pytest.mark.parametrize("method", METHODS)
def test_each_seed_logs_what_its_single_run_logs(tmp_path, method):
    cfg = tiny_config(tmp_path, method, epochs=4, min_buffer_size=3 * 4 * 50)  # updates in epochs 2 and 3
    single = [train(c) for c in _seeds(cfg, (3, 5), tmp_path / "single")]
    together = train_seeds(_seeds(cfg, (3, 5), tmp_path / "together"), report=lambda line: None)
    for a, b in zip(single, together, strict=True):
        ca, cb = _columns(a), _columns(b)
        assert set(ca) == set(cb)
        for name in ("epoch", "env_steps", "grad_steps", "buffer_size"):
            assert cb[name] == ca[name], name
        # Before the first update the policy is the initial one: the epochs are bit-identical.
        for name in ca:
            if not name.startswith(("time_", "wall_time")):
                assert cb[name][:2] == ca[name][:2], name
        for name in COMPARED:
            if name in ca:
                assert np.isfinite(np.asarray(cb[name][2:], float)).all(), name


def test_the_cpu_preset_stacks_every_method(tmp_path):
    from rsd.agent import build_agent
    from rsd.config import make_config, resolve

    stacked = {}
    for method in METHODS:
        cfg = resolve(make_config("cpu", method, "pointmaze-large", hidden_dim=32))
        m, _, _ = build_agent(cfg, 4, 2, "cpu")
        stacked[method] = StackedMethod.supports(cfg, m)
    assert stacked == {"rsd": True, "metra": True, "lsd": True, "diayn": True, "dads": True}
    discrete = resolve(make_config("cpu", "diayn", "pointmaze-large", hidden_dim=32, skill_type="discrete"))
    assert StackedMethod.supports(discrete, build_agent(discrete, 4, 2, "cpu")[0])
    assert StackedSAC.supports(resolve(make_config("cpu", "lsd", "pointmaze-large")))
    assert not StackedSAC.supports(resolve(make_config("cpu", "rsd", "pointmaze-large", precision="bf16")))


def _first_paths(run_dir):
    path = list_checkpoints(run_dir)[-1]
    cfg = RunDir.open(run_dir).config
    from rsd.config import config_hash

    _, buffer = load_checkpoint(path, config_hash(cfg), expected_config=cfg)
    return buffer.get(np.arange(len(buffer)))


def test_a_seeds_collection_does_not_depend_on_the_seeds_beside_it(tmp_path):
    # Two epochs before the buffer is ready: the last checkpoint's buffer holds exactly the paths collected.
    cfg = tiny_config(tmp_path, "rsd", epochs=2, checkpoint_every=1, min_buffer_size=2_000)
    alone = train_seeds(_seeds(cfg, (3,), tmp_path / "alone"), report=lambda line: None)[0]
    among = train_seeds(_seeds(cfg, (1, 3, 8, 9), tmp_path / "among"), report=lambda line: None)[1]
    a, b = _first_paths(alone), _first_paths(among)
    assert len(a["obs"]) == 4 * 2 * 50
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    other = _first_paths(train_seeds(_seeds(cfg, (4,), tmp_path / "other"), report=lambda line: None)[0])
    assert not np.array_equal(a["actions"], other["actions"])  # and the seed matters


def test_a_seeds_training_does_not_depend_on_which_seeds_are_beside_it(tmp_path):
    cfg = tiny_config(tmp_path, "rsd", epochs=4)
    a = train_seeds(_seeds(cfg, (3, 1), tmp_path / "a"), report=lambda line: None)[0]
    b = train_seeds(_seeds(cfg, (3, 8), tmp_path / "b"), report=lambda line: None)[0]
    ca, cb = _columns(a), _columns(b)
    for name in COMPARED:
        assert ca[name] == cb[name], name


# stacked (RSD; DADS, whose rewards draw from each seed's stream), and seed after seed inside the group (bf16)
@pytest.mark.parametrize("method,precision", [("rsd", "fp32"), ("dads", "fp32"), ("diayn", "bf16")])
def test_a_group_resumed_after_a_checkpoint_continues_exactly(tmp_path, method, precision):
    cfg = tiny_config(tmp_path, method, epochs=6, checkpoint_every=3, precision=precision)
    whole = train_seeds(_seeds(cfg, (0, 1), tmp_path / "whole"), report=lambda line: None)
    short = dataclasses.replace(cfg, total_env_steps=cfg.total_env_steps // 2)
    first = train_seeds(_seeds(short, (0, 1), tmp_path / "parts"), report=lambda line: None)
    resumed = train_seeds(_seeds(cfg, (0, 1), tmp_path / "parts"), first, report=lambda line: None)
    assert resumed == first
    for a, b in zip(whole, resumed, strict=True):
        ca, cb = _columns(a), _columns(b)
        assert cb["epoch"] == list(range(1, 7))
        for name in COMPARED:
            if name in ca:
                assert cb[name] == ca[name], name


def test_seeds_resumed_from_different_epochs_catch_up(tmp_path):
    cfg = tiny_config(tmp_path, "metra", epochs=6, checkpoint_every=3)
    short = dataclasses.replace(cfg, total_env_steps=cfg.total_env_steps // 2)
    behind = train_seeds(_seeds(short, (0,), tmp_path / "runs"), report=lambda line: None)[0]
    ahead = train_seeds(_seeds(cfg, (1,), tmp_path / "runs"), report=lambda line: None)[0]
    train_seeds(_seeds(cfg, (0, 1), tmp_path / "runs"), [behind, ahead], report=lambda line: None)
    alone = train_seeds(_seeds(cfg, (0,), tmp_path / "alone"), report=lambda line: None)[0]
    assert _columns(behind)["epoch"] == list(range(1, 7))
    assert _columns(behind)["loss_q"] == _columns(alone)["loss_q"]  # it trained its last 3 epochs alone
    assert _columns(ahead)["epoch"] == list(range(1, 7))


def test_a_diverging_seed_stops_alone(tmp_path, monkeypatch):
    cfg = tiny_config(tmp_path, "lsd", epochs=5, checkpoint_every=2, grad_steps_per_epoch=2)
    real = METRA.rewards

    def rewards(self, batch):  # poison seed 1's rewards: row 1 of the stacked ones, or its own run's
        r = real(self, batch)
        if not self.poisoned():
            return r
        if r.ndim == 2:  # the seeds stacked, in the order (0, 1, 2)
            r = r.clone()
            r[1] = torch.nan
            return r
        return r * torch.nan if self.cfg.seed == 1 else r

    calls = {}

    def poisoned(self):
        calls[id(self)] = calls.get(id(self), 0) + 1
        return calls[id(self)] > 2 * 4  # 2 steps an epoch: from epoch 4 on

    monkeypatch.setattr(METRA, "rewards", rewards)
    monkeypatch.setattr(METRA, "poisoned", poisoned, raising=False)
    lines = []
    paths, failed = train_group(_seeds(cfg, (0, 1, 2), tmp_path / "runs"), report=lines.append)
    assert list(failed) == [1]
    assert isinstance(failed[1], TrainingDiverged) and "non-finite q loss" in str(failed[1])
    assert any(line.startswith("seed 1 stopped") for line in lines)
    assert _columns(paths[0])["epoch"] == list(range(1, 6)) and _columns(paths[2])["epoch"] == list(range(1, 6))
    assert _columns(paths[1])["epoch"] == list(range(1, 5))  # its last good checkpoint and rows are kept
    assert list_checkpoints(paths[1])[-1].name == "epoch_000004"
    with pytest.raises(TrainingDiverged):
        train_seeds(_seeds(cfg, (1,), tmp_path / "again"), report=lines.append)


def test_a_group_must_share_its_configuration(tmp_path):
    cfg = tiny_config(tmp_path, "rsd")
    with pytest.raises(ConfigError, match="differs from seed 0 in batch_size"):
        check_group([dataclasses.replace(cfg, seed=0), dataclasses.replace(cfg, seed=1, batch_size=64)])
    with pytest.raises(ConfigError, match="each seed may appear once"):
        check_group([dataclasses.replace(cfg, seed=2), dataclasses.replace(cfg, seed=2)])
    with pytest.raises(ConfigError, match="at most 64"):
        check_group([dataclasses.replace(cfg, seed=s) for s in range(65)])
    assert not (tmp_path / "runs").exists()  # refused before anything was written
