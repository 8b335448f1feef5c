"""SAC state round trip, snapshots, acting and bf16 mode."""

import io

import pytest
import torch
from _train_cfg import ACTION_DIM, OBS_DIM, SKILL_DIM, make_cfg, random_batch

from rsd.sac import SAC


def make_sac(seed=0, **over):
    torch.manual_seed(seed)
    return SAC(make_cfg(**over), OBS_DIM, SKILL_DIM, ACTION_DIM, "cpu")


def through_bytes(state):
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=True)


def test_state_dict_round_trip_gives_identical_outputs_and_next_update():
    sac = make_sac(seed=0)
    for i in range(3):
        sac.update(random_batch(seed=i), torch.randn(32))
    other = make_sac(seed=123)
    other.load_state_dict(through_bytes(sac.state_dict()))

    obs, z = torch.randn(5, OBS_DIM), torch.randn(5, SKILL_DIM)
    assert torch.equal(sac.act(obs, z, deterministic=True), other.act(obs, z, deterministic=True))
    torch.manual_seed(4)
    v1 = sac.value(obs[0], z, 3)
    torch.manual_seed(4)
    assert torch.equal(v1, other.value(obs[0], z, 3))

    batch, rewards = random_batch(seed=10), torch.randn(32)
    torch.manual_seed(5)
    m1 = sac.update(batch, rewards)
    torch.manual_seed(5)
    m2 = other.update(batch, rewards)
    assert m1 == m2
    for a, b in zip(sac.state_dict()["q_target"].values(), other.state_dict()["q_target"].values()):
        assert torch.equal(a, b)
    for a, b in zip(sac.policy.parameters(), other.policy.parameters()):
        assert torch.equal(a, b)
    assert torch.equal(sac.log_alpha, other.log_alpha)


def test_load_state_dict_rejects_wrong_keys():
    sac = make_sac()
    state = sac.state_dict()
    del state["opt_alpha"]
    with pytest.raises(ValueError, match="opt_alpha"):
        sac.load_state_dict(state)


def test_snapshot_is_frozen_and_values_like_the_agent_at_snapshot_time():
    sac = make_sac()
    sac.update(random_batch(seed=1), torch.randn(32))
    snap = sac.snapshot()
    s0, z = torch.randn(OBS_DIM), torch.randn(4, SKILL_DIM)
    torch.manual_seed(0)
    at_snapshot = sac.value(s0, z, 3)
    torch.manual_seed(0)
    assert torch.equal(snap.value(s0, z, 3), at_snapshot)
    for i in range(3):
        sac.update(random_batch(seed=2 + i), torch.randn(32) * 10)
    torch.manual_seed(0)
    assert torch.equal(snap.value(s0, z, 3), at_snapshot)
    torch.manual_seed(0)
    assert not torch.equal(sac.value(s0, z, 3), at_snapshot)
    assert all(not p.requires_grad for p in [*snap.policy.parameters(), *snap.q.parameters()])
    assert not hasattr(snap, "q_target")


def test_act_returns_bounded_float32_actions_and_mode_when_deterministic():
    sac = make_sac()
    obs, z = torch.randn(6, OBS_DIM), torch.randn(6, SKILL_DIM)
    a = sac.act(obs, z, deterministic=False)
    assert a.shape == (6, ACTION_DIM) and a.dtype == torch.float32 and a.abs().max() <= 1
    mean, _ = sac.policy(torch.cat([obs, z], 1))
    assert torch.equal(sac.act(obs, z, deterministic=True), torch.tanh(mean))
    assert not torch.equal(sac.act(obs, z, deterministic=False), sac.act(obs, z, deterministic=False))
    with torch.inference_mode():  # as rsd.envs.collect calls a Policy
        assert torch.equal(sac(obs, z, True), torch.tanh(mean))


def test_bf16_update_is_finite_and_outputs_fp32():
    sac = make_sac(precision="bf16")
    for i in range(3):
        metrics = sac.update(random_batch(seed=i), torch.randn(32))
    assert all(torch.isfinite(torch.tensor(v)) for v in metrics.values())
    obs, z = torch.randn(4, OBS_DIM), torch.randn(4, SKILL_DIM)
    assert sac.act(obs, z, deterministic=False).dtype == torch.float32
    assert sac.value(obs[0], z, 3).dtype == torch.float32
    assert all(p.dtype == torch.float32 for p in sac.policy.parameters())  # fp32 master weights


def test_bf16_acting_and_value_estimates_are_computed_in_fp32():
    """Acting and the regret's V(z) skip autocast under bf16: same numbers as the fp32 agent's."""
    bf16, fp32 = make_sac(seed=4, precision="bf16"), make_sac(seed=4)
    obs, z = torch.randn(8, OBS_DIM), torch.randn(8, SKILL_DIM)
    assert torch.equal(bf16.act(obs, z, deterministic=True), fp32.act(obs, z, deterministic=True))
    torch.manual_seed(0)
    v_bf16 = bf16.value(obs[0], z, 3)
    torch.manual_seed(0)
    v_fp32 = fp32.value(obs[0], z, 3)
    assert torch.equal(v_bf16, v_fp32)
    torch.manual_seed(0)
    assert torch.equal(bf16.snapshot().value(obs[0], z, 3), v_fp32)
