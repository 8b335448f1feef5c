"""rsd.methods.generator.SkillGenerator: RSD's regret-aware skill generator and population (docs/reference.md §7)."""

from __future__ import annotations

import copy
import dataclasses
import io
import json
import math
import types
from pathlib import Path

import numpy as np
import pytest
import torch
from _generator_cfg import first_coordinate, make_cfg, place_members
from numpy.testing import assert_allclose

from rsd.config import ConfigError, make_config, validate
from rsd.dists import tanh_normal_log_prob_of_data
from rsd.methods.generator import (
    INFO_KEYS,
    SkillGenerator,
    confidence_terms,
    kl_surrogate,
    mixture_log_prob,
)

READY_EPOCH = 3  # buffer ready during epoch 2 => epoch 3 is the first generator epoch (docs/reference.md §3)


def run_epochs(gen, epochs, regret=first_coordinate, start=0, ready_epoch=READY_EPOCH, seed=123):
    """Drive the generator like the trainer: select, 'roll out', record ψ of the final states."""
    rng = np.random.default_rng(seed + start)
    log = []
    for epoch in range(start, start + epochs):
        skills, info, _ = gen.select_skills(epoch >= ready_epoch, regret)
        finals = np.tanh(0.5 * skills + 0.1 * rng.standard_normal(skills.shape)).astype(np.float32)
        gen.record_final_states(finals)
        log.append((epoch, skills, info))
    return log


def boundary_epochs(log):
    return [epoch for epoch, _, info in log if info["stage_boundary"] == 1.0]




def reference_tanh_log_prob(x, mu, sigma, eps=1e-6):
    """garage TanhNormal.log_prob(value) written with torch.distributions, for cross-checking."""
    u = torch.log((1 + eps + x) / (1 + eps - x)) / 2
    normal = torch.distributions.Independent(torch.distributions.Normal(mu, sigma), 1)
    return normal.log_prob(u) - torch.log((1 - x**2).clamp(0, 1) + eps).sum(-1)


# ---- skills ---------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 4])
def test_pre_ready_skills_are_unit_vectors_and_touch_nothing(dim):
    gen = SkillGenerator(make_cfg(), dim, seed=0, device="cpu")

    def never(z):
        raise AssertionError("regret must not be called before the buffer is ready")

    for _ in range(5):
        skills, info, _ = gen.select_skills(False, never)
        assert skills.shape == (16, dim) and skills.dtype == np.float32
        assert_allclose(np.linalg.norm(skills, axis=1), 1.0, rtol=1e-6)
        assert info["stage_boundary"] == 0.0 and math.isnan(info["gen_loss"])
    assert gen.stage_epoch == 0
    # Directions are spread out, not a constant vector.
    assert np.std(skills[:, 0]) > 0.2


def test_skills_are_clamped_into_the_cube():
    gen = SkillGenerator(make_cfg(), 2, seed=1, device="cpu")
    place_members(gen, [[0.95, -0.95], [-0.95, 0.95]], sigma=0.5)
    skills = np.concatenate([gen.select_skills(True, first_coordinate)[0] for _ in range(5)])
    assert skills.min() >= -1.0 and skills.max() <= 1.0
    assert np.isclose(np.abs(skills), 1.0).sum() > 10  # Normal(±0.95, 0.5) overshoots often


def test_uniform_explore_type_never_has_boundaries():
    gen = SkillGenerator(make_cfg(explore_type="uniform"), 3, seed=2, device="cpu")

    def never(z):
        raise AssertionError("uniform exploration needs no regret")

    log = run_epochs(gen, 30, regret=never)
    assert boundary_epochs(log) == []
    ready = np.concatenate([skills for epoch, skills, _ in log if epoch >= READY_EPOCH])
    assert ready.min() >= -1 and ready.max() <= 1
    assert np.abs(np.linalg.norm(ready, axis=1) - 1).max() > 0.1  # not unit vectors any more


# ---- stage boundaries -----------------------------------------------------------------------


def test_authors_stage_rule_boundaries_when_every_generator_is_accepted():
    # dedup_threshold 0 never rejects (distances are never < 0), so |P_z| grows by one per stage.
    gen = SkillGenerator(make_cfg(dedup_threshold=0.0, gen_steps=2), 2, seed=3, device="cpu")
    log = run_epochs(gen, 40)
    assert boundary_epochs(log) == [6, 12, 21, 33]
    sizes = [info["population_size"] for epoch, _, info in log if epoch in (6, 12, 21, 33)]
    assert sizes == [2.0, 3.0, 4.0, 5.0]


def test_authors_stage_rule_when_every_generator_is_rejected():
    gen = SkillGenerator(make_cfg(dedup_threshold=100.0, gen_steps=2), 2, seed=3, device="cpu")
    log = run_epochs(gen, 20)
    assert boundary_epochs(log) == [6, 9, 12, 15, 18]
    assert all(info["accepted"] == 0.0 for _, _, info in log if info["stage_boundary"])


def test_fixed_stage_rule():
    gen = SkillGenerator(make_cfg(stage_rule="fixed", fixed_stage_epochs=4, gen_steps=2), 2, 4, "cpu")
    log = run_epochs(gen, 20)
    assert boundary_epochs(log) == [7, 11, 15, 19]


class Recorder:
    """A regret function that remembers the generator's state at every call."""

    def __init__(self, gen, fn=first_coordinate):
        self.gen, self.fn, self.calls = gen, fn, []

    def __call__(self, z):
        mu, sigma = self.gen.generator_params()
        self.calls.append(
            {"z": z.clone(), "mu": mu, "sigma": sigma, "adam_state": len(self.gen._optimizer.state)}
        )
        return self.fn(z)


def test_each_stage_starts_from_the_reset_generator_with_a_fresh_adam():
    gen = SkillGenerator(make_cfg(dedup_threshold=0.0, gen_steps=5), 2, seed=5, device="cpu")
    recorder = Recorder(gen)
    firsts = []
    for epoch in range(25):
        before = len(recorder.calls)
        skills, info, _ = gen.select_skills(epoch >= READY_EPOCH, recorder)
        gen.record_final_states(np.tanh(skills))
        if info["stage_boundary"]:
            assert len(recorder.calls) - before == 5
            firsts.append(recorder.calls[before])
            mu, _ = gen.generator_params()
            assert mu.abs().max() > 1e-3  # training moved it, so the next reset is visible
    assert len(firsts) == 3
    for call in firsts:
        assert torch.equal(call["mu"], torch.zeros(2))
        assert_allclose(call["sigma"].numpy(), 0.3, rtol=1e-6)
        assert call["adam_state"] == 0


@pytest.mark.parametrize("steps", [100, 7])
def test_exactly_gen_steps_generator_steps_per_boundary(steps):
    gen = SkillGenerator(make_cfg(gen_steps=steps), 2, seed=6, device="cpu")
    recorder = Recorder(gen)
    log = run_epochs(gen, 7, regret=recorder)
    assert boundary_epochs(log) == [6]
    assert len(recorder.calls) == steps
    assert all(call["z"].shape == (16, 2) for call in recorder.calls)
    adam_steps = [state["step"] for state in gen._optimizer.state.values()]
    assert [int(s) for s in adam_steps] == [steps, steps]


# ---- population window ----------------------------------------------------------------------


@pytest.mark.parametrize(("offset", "accepted"), [(0.09, False), (0.11, True)])
def test_duplicate_generators_are_discarded(offset, accepted):
    # gen_steps 0: the "trained" generator is the reset one, mean tanh(0) = 0.
    gen = SkillGenerator(make_cfg(gen_steps=0), 2, seed=7, device="cpu")
    gen._population.remove(0)
    place_members(gen, [[offset * 0.6, offset * 0.8]])  # at distance `offset` from the origin
    log = run_epochs(gen, 7)
    (boundary,) = [info for _, _, info in log if info["stage_boundary"]]
    assert boundary["accepted"] == float(accepted)
    assert boundary["population_size"] == (2.0 if accepted else 1.0)


def test_trained_generator_far_from_the_window_is_accepted_and_rejected_when_close():
    far = SkillGenerator(make_cfg(gen_kl_weight=0.0, gen_conf_weight=0.0), 2, seed=8, device="cpu")
    log = run_epochs(far, 7)
    assert log[6][2]["accepted"] == 1.0
    new_member = far.population_members()[-1]
    assert new_member[2][0] > 0.5 and new_member[1][0] == pytest.approx(far.generator_params()[0][0].item())

    # Constant regret: R_hat = 0 and no regulariser, so the generator stays at the initial member.
    still = SkillGenerator(make_cfg(gen_kl_weight=0.0, gen_conf_weight=0.0), 2, seed=8, device="cpu")
    log = run_epochs(still, 7, regret=lambda z: torch.ones(z.shape[0]))
    assert log[6][2]["accepted"] == 0.0 and len(still.population_members()) == 1


def test_full_window_pops_the_member_with_the_lowest_mean_regret():
    cfg = make_cfg(population_size=3, gen_steps=3, dedup_threshold=0.0)
    gen = SkillGenerator(cfg, 2, seed=9, device="cpu")
    # Member 2 has a wide TanhNormal near the edge: Normal(0.95, 0.5) samples would leave the cube.
    right, left = place_members(gen, [[0.95, 0.0], [-0.8, 0.0]], sigma=0.5)
    recorder = Recorder(gen)
    log = run_epochs(gen, 3 + 9 + 1, regret=recorder)  # stage length 3·|P_z| = 9 ready epochs
    (boundary,) = [info for _, _, info in log if info["stage_boundary"]]
    assert boundary["popped"] == 1.0
    ids = [member[0] for member in gen.population_members()]
    assert left not in ids and 0 in ids and right in ids and len(ids) == 3
    assert len(recorder.calls) == 3 + 3  # one [B, d] pop batch per member, then the 3 steps
    pop_batches = [call["z"] for call in recorder.calls[:3]]
    assert all(batch.shape == (16, 2) for batch in pop_batches)
    # The pop samples come from each member's own TanhNormal: inside the open cube, centred at μ_j.
    right_batch = pop_batches[1]
    assert right_batch.abs().max() < 1.0
    assert abs(torch.atanh(right_batch[:, 0]).mean().item() - np.arctanh(0.95)) < 0.5


def reference_weights(new, last, means, stds, max_size, factor):
    def max_log_prob(points):
        if len(points) == 0:
            return np.zeros(len(means))
        diff = (points[None, :, :] - means[:, None, :]) / stds[:, None, :]
        log_n = -0.5 * (diff**2).sum(-1) - np.log(stds).sum(-1)[:, None] - 0.5 * means.shape[1] * np.log(2 * np.pi)
        return log_n.max(axis=1)

    scores = max_log_prob(new) - max_log_prob(last)
    p = np.exp(scores - scores.max())
    p /= p.sum()
    p = np.maximum(p, factor / max_size)
    return p / p.sum()


def test_greedy_mixture_weights_match_softmax_with_floor():
    gen = SkillGenerator(make_cfg(), 2, seed=10, device="cpu")
    place_members(gen, [[0.5, 0.5], [-0.5, 0.4], [0.1, -0.7], [0.8, -0.2]], sigma=0.15)
    rng = np.random.default_rng(0)
    first = rng.uniform(-1, 1, (16, 2))
    second = np.clip(rng.normal([0.5, 0.5], 0.1, (16, 2)), -1, 1)
    gen.record_final_states(first)
    gen.record_final_states(second)  # new_trial = second, last_trial = first
    gen.select_skills(True, first_coordinate)
    members = gen.population_members()
    means = np.array([m[2] for m in members])
    stds = np.array([m[3] for m in members])
    expected = reference_weights(second, first, means, stds, max_size=20, factor=0.1)
    assert_allclose(gen.population_weights(), expected, rtol=1e-9, atol=1e-12)
    assert (expected <= 0.005 / expected.sum() + 1e-12).any()  # the floor is active here


def test_greedy_weights_with_empty_lists_count_the_empty_term_as_zero():
    gen = SkillGenerator(make_cfg(), 2, seed=11, device="cpu")
    place_members(gen, [[0.5, 0.5], [-0.5, 0.4]])
    gen.select_skills(True, first_coordinate)
    assert_allclose(gen.population_weights(), 1 / 3)  # no lists at all: scores 0, uniform
    new = np.array([[0.5, 0.5]])
    gen.record_final_states(new)  # only new_trial is non-empty
    gen.select_skills(True, first_coordinate)
    members = gen.population_members()
    means, stds = np.array([m[2] for m in members]), np.array([m[3] for m in members])
    expected = reference_weights(new, np.zeros((0, 2)), means, stds, max_size=20, factor=0.1)
    assert_allclose(gen.population_weights(), expected, rtol=1e-9)


def test_final_state_lists_follow_the_authors_bookkeeping():
    gen = SkillGenerator(make_cfg(gen_steps=1, dedup_threshold=0.0), 1, seed=12, device="cpu")

    def epoch_points(epoch):
        return np.full((16, 1), epoch / 100.0)

    for epoch in range(9):
        state = gen.state_dict()
        if epoch == 8:
            # Last boundary b = 6: new_trial = epoch 7, last_trial = epochs 5..6, SfRepr = 6..7.
            assert set(state["new_trial"].numpy().ravel()) == {0.07}
            assert set(np.round(state["last_trial"].numpy().ravel(), 6)) == {0.05, 0.06}
            assert set(np.round(state["stage_states"].numpy().ravel(), 6)) == {0.06, 0.07}
        skills, info, _ = gen.select_skills(epoch >= READY_EPOCH, first_coordinate)
        if epoch == 6:
            assert info["stage_boundary"] == 1.0
            assert len(gen.state_dict()["last_trial"]) == 0 and len(gen.state_dict()["stage_states"]) == 0
        gen.record_final_states(epoch_points(epoch))


# ---- the generator objective ----------------------------------------------------------------


def test_chunked_confidence_equals_the_authors_reshape_and_re_view():
    torch.manual_seed(0)
    batch, dim, n = 16, 3, 100  # 100 -> truncated to 96 = 6 per chunk
    points = torch.rand(n, dim) * 1.98 - 0.99
    mu = torch.randn(dim, requires_grad=True)
    sigma = (torch.rand(dim) * 0.4 + 0.1).requires_grad_(True)

    ours = confidence_terms(tanh_normal_log_prob_of_data(points, mu, sigma), batch, "chunked")
    ours.sum().backward()
    our_grads = mu.grad.clone(), sigma.grad.clone()
    mu.grad, sigma.grad = None, None

    # The authors: dist_z has batch [B, d] (identical rows); x = buffer[:96].reshape(-1, B, d);
    # log_prob -> [N/B, B]; .view(B, -1) (not a transpose); max over dim 1; clamp(max=0).
    x = points[: (n // batch) * batch].reshape(-1, batch, dim)
    log_probs = reference_tanh_log_prob(x, mu.expand(batch, dim), sigma.expand(batch, dim))
    reference = torch.max(log_probs.view(batch, -1), dim=1)[0].clamp(max=0)
    reference.sum().backward()

    assert ours.shape == (batch,)
    assert_allclose(ours.detach().numpy(), reference.detach().numpy(), rtol=1e-5, atol=1e-5)
    assert_allclose(our_grads[0].numpy(), mu.grad.numpy(), rtol=1e-4, atol=1e-5)
    assert_allclose(our_grads[1].numpy(), sigma.grad.numpy(), rtol=1e-4, atol=1e-5)
    # A transpose instead of the re-view would give different chunks.
    transposed = torch.max(log_probs.t(), dim=1)[0].clamp(max=0)
    assert not torch.allclose(transposed, reference)


def test_global_confidence_and_small_buffer_fallbacks():
    log_q = torch.tensor([-3.0, -0.5, -2.0, 1.5, -1.0])
    assert confidence_terms(log_q, 2, "global").tolist() == [0.0]  # max 1.5 clamped to 0
    assert confidence_terms(log_q[:3], 2, "global").tolist() == [-0.5]
    assert confidence_terms(log_q, 2, "chunked").tolist() == [-0.5, 0.0]  # chunks [0,1], [2,3]
    assert confidence_terms(log_q, 8, "chunked").tolist() == [-3.0, -0.5, -2.0, 0.0, -1.0]
    assert confidence_terms(log_q[:0], 8, "chunked").numel() == 0


def test_tanh_normal_log_prob_matches_the_reference_and_stays_finite_at_the_edges():
    mu, sigma = torch.tensor([0.3, -0.2]), torch.tensor([0.3, 0.5])
    x = torch.tensor([[0.1, -0.4], [0.99, -0.999], [1.0, -1.0]])
    assert_allclose(
        tanh_normal_log_prob_of_data(x, mu, sigma).numpy(), reference_tanh_log_prob(x, mu, sigma).numpy(), rtol=1e-5
    )
    assert torch.isfinite(tanh_normal_log_prob_of_data(torch.tensor([[1.2, -3.0]]), mu, sigma)).all()
    # At interior points it is the change-of-variables density of tanh(N(mu, sigma)).
    exact = torch.distributions.TransformedDistribution(
        torch.distributions.Independent(torch.distributions.Normal(mu.double(), sigma.double()), 1),
        [torch.distributions.TanhTransform()],
    ).log_prob(x[:1].double())
    ours = tanh_normal_log_prob_of_data(x[:1].double(), mu.double(), sigma.double())
    assert_allclose(ours.numpy(), exact.numpy(), atol=1e-5)


def test_kl_surrogate_matches_a_hand_computation():
    rng = np.random.default_rng(3)
    z = rng.uniform(-0.9, 0.9, (16, 2))
    log_q = rng.normal(size=16)
    means = rng.uniform(-0.8, 0.8, (3, 2))
    stds = rng.uniform(0.1, 0.5, (3, 2))
    density = np.zeros(16)
    for m, s in zip(means, stds):
        density += np.prod(np.exp(-0.5 * ((z - m) / s) ** 2) / (s * np.sqrt(2 * np.pi)), axis=1) / 3
    expected = density * (np.log(density) - log_q)

    z_t = torch.tensor(z, requires_grad=True)
    kl = kl_surrogate(z_t, torch.tensor(log_q), torch.tensor(means), torch.tensor(stds))
    assert_allclose(kl.detach().numpy(), expected, rtol=1e-10)
    kl.sum().backward()  # gradient flows through the reparameterised z
    assert torch.isfinite(z_t.grad).all() and z_t.grad.abs().sum() > 0
    mixture = torch.distributions.MixtureSameFamily(
        torch.distributions.Categorical(probs=torch.ones(3, dtype=torch.float64) / 3),
        torch.distributions.Independent(torch.distributions.Normal(torch.tensor(means), torch.tensor(stds)), 1),
    )
    ours = mixture_log_prob(torch.tensor(z), torch.tensor(means), torch.tensor(stds))
    assert_allclose(ours.numpy(), mixture.log_prob(torch.tensor(z)).numpy(), rtol=1e-10)


@pytest.mark.parametrize("dim", [2, 4])
def test_generator_moves_toward_high_regret_skills(dim):
    gen = SkillGenerator(make_cfg(gen_kl_weight=0.0, gen_conf_weight=0.0), dim, seed=13, device="cpu")
    log = run_epochs(gen, 7)  # one boundary, 100 steps of R(z) = z[0]
    assert boundary_epochs(log) == [6]
    mu, _ = gen.generator_params()
    assert mu[0] > 1.0
    assert mu[1:].abs().max() < 0.5 * mu[0]
    assert log[6][2]["regret_mean"] > 0.5  # its samples now sit at high z[0]


def test_mc_kl_mode_pushes_q_away_from_the_window():
    cfg = make_cfg(kl_mode="mc", gen_conf_weight=0.0, gen_kl_weight=1.0)
    gen = SkillGenerator(cfg, 2, seed=14, device="cpu")
    log = run_epochs(gen, 7, regret=lambda z: torch.zeros(z.shape[0]))  # only the KL term acts
    info = log[6][2]
    assert math.isfinite(info["gen_kl"]) and math.isfinite(info["gen_loss"])

    def mc_kl(mu, sigma):
        torch.manual_seed(0)
        window = torch.randn(20000, 2) * 0.3  # the initial window Normal(0, 0.3)
        window = window.clamp(-1 + 1e-6, 1 - 1e-6)
        log_p = mixture_log_prob(window, torch.zeros(1, 2), torch.full((1, 2), 0.3))
        return (log_p - tanh_normal_log_prob_of_data(window, mu, sigma)).mean().item()

    mu, sigma = gen.generator_params()
    assert mc_kl(mu, sigma) > mc_kl(torch.zeros(2), torch.full((2,), 0.3)) + 0.1


def test_global_confidence_mode_runs_a_stage():
    gen = SkillGenerator(make_cfg(confidence_mode="global", gen_steps=10), 2, seed=15, device="cpu")
    info = run_epochs(gen, 7)[6][2]
    assert info["stage_boundary"] == 1.0 and math.isfinite(info["gen_confidence"])
    assert info["gen_confidence"] <= 0.0


# ---- info and regret contract ---------------------------------------------------------------


def test_info_has_the_same_float_keys_every_epoch_and_value_when_regret_gives_it():
    gen = SkillGenerator(make_cfg(gen_steps=3), 2, seed=16, device="cpu")

    def regret_and_value(z):
        return z[:, 0], 10.0 + z[:, 1]

    log = run_epochs(gen, 8, regret=regret_and_value)
    for epoch, _, info in log:
        assert tuple(info) == INFO_KEYS and all(type(v) is float for v in info.values())
        assert info["population_size"] >= 1 and math.isfinite(info["population_entropy"])
    boundary = log[6][2]
    assert 9.0 < boundary["gen_value"] < 11.0
    for key in ("gen_loss", "gen_log_q", "gen_entropy", "gen_kl", "gen_confidence", "regret_mean"):
        assert math.isfinite(boundary[key]), key
    assert math.isnan(log[7][2]["gen_loss"]) and math.isnan(log[7][2]["accepted"])
    assert boundary["gen_entropy"] == pytest.approx(
        float((0.5 + 0.5 * math.log(2 * math.pi) + torch.log(gen.generator_params()[1])).sum()), abs=0.2
    )


def test_regret_with_a_wrong_shape_or_nan_is_refused():
    gen = SkillGenerator(make_cfg(gen_steps=2), 2, seed=17, device="cpu")
    with pytest.raises(ValueError, match="16 values"):
        run_epochs(gen, 7, regret=lambda z: z)
    gen = SkillGenerator(make_cfg(gen_steps=2), 2, seed=17, device="cpu")
    with pytest.raises(ValueError, match="non-finite"):
        run_epochs(gen, 7, regret=lambda z: torch.full((z.shape[0],), float("nan")))


def test_record_final_states_validates_its_input():
    gen = SkillGenerator(make_cfg(), 2, seed=18, device="cpu")
    with pytest.raises(ValueError, match="psi_final"):
        gen.record_final_states(np.zeros((16, 3)))
    with pytest.raises(ValueError, match="finite"):
        gen.record_final_states(np.full((16, 2), np.nan))
    gen.record_final_states(torch.zeros(16, 2))  # tensors are accepted too


# ---- state ----------------------------------------------------------------------------------


def infos_equal(a, b):
    return all((math.isnan(a[k]) and math.isnan(b[k])) or a[k] == b[k] for k in INFO_KEYS)


@pytest.mark.parametrize("kl_mode", ["authors", "mc"])
def test_state_dict_round_trip_continues_identically(kl_mode):
    cfg = make_cfg(gen_steps=10, kl_mode=kl_mode, population_size=3)
    original = SkillGenerator(cfg, 2, seed=19, device="cpu")
    run_epochs(original, 20)  # boundaries at 6 and 12, mid-stage now
    state = original.state_dict()
    buffer = io.BytesIO()
    torch.save(state, buffer)
    buffer.seek(0)
    restored = SkillGenerator(cfg, 2, seed=999, device="cpu")
    restored.load_state_dict(torch.load(buffer, weights_only=True))
    json.dumps(state["population"])
    json.dumps(state["rng"])

    a = run_epochs(original, 25, start=20)  # through boundaries 21 and 33 (with a pop at 33)
    b = run_epochs(restored, 25, start=20)
    assert boundary_epochs(a) == boundary_epochs(b) and len(boundary_epochs(a)) >= 2
    for (_, skills_a, info_a), (_, skills_b, info_b) in zip(a, b):
        assert np.array_equal(skills_a, skills_b)
        assert infos_equal(info_a, info_b)
    assert any(info["popped"] == 1.0 for _, _, info in a)


def test_a_version_1_state_continues_as_the_code_that_wrote_it():
    """tests/data/skill_generator_v1.pt: the state of test_state_dict_round_trip_continues_identically's generator
    at epoch 20, written by the version-1 code (which kept each member's pre-tanh mean beside the population),
    with the skills and infos that code drew over the next 25 epochs (two boundaries, a pop)."""
    saved = torch.load(Path(__file__).parent / "data" / "skill_generator_v1.pt", weights_only=True)
    assert saved["state"]["version"] == 1 and saved["state"]["population"]["version"] == 1
    assert saved["info_keys"] == list(INFO_KEYS)
    gen = SkillGenerator(make_cfg(gen_steps=10, kl_mode="authors", population_size=3), 2, seed=999, device="cpu")
    gen.load_state_dict(saved["state"])
    means = {g["id"]: g["mu"] for g in saved["state"]["generators"]}
    assert [m[1].tolist() for m in gen.population_members()] == [means[i] for i in gen._population.ids()]
    log = run_epochs(gen, 25, start=20)
    assert np.array_equal(np.stack([s for _, s, _ in log]), saved["skills"].numpy())
    infos = torch.tensor([[info[k] for k in INFO_KEYS] for _, _, info in log], dtype=torch.float64)
    assert torch.equal(infos.nan_to_num(-7.0), saved["infos"].nan_to_num(-7.0))
    # Written again, it is a version-2 state: the population holds the pre-tanh means, nothing beside it.
    state = gen.state_dict()
    assert state["version"] == 2 and "generators" not in state
    assert state["population"]["generator_means"] == [m[1].tolist() for m in gen.population_members()]


def test_a_version_1_state_whose_two_copies_disagree_is_refused():
    saved = torch.load(Path(__file__).parent / "data" / "skill_generator_v1.pt", weights_only=True)
    gen = SkillGenerator(make_cfg(gen_steps=10, kl_mode="authors", population_size=3), 2, seed=999, device="cpu")
    bad = copy.deepcopy(saved["state"])
    bad["generators"][0]["sigma"][0] += 0.5
    with pytest.raises(ValueError, match="sigma differs"):
        gen.load_state_dict(bad)
    bad = copy.deepcopy(saved["state"])
    bad["generators"].pop()
    with pytest.raises(ValueError, match="ids do not match"):
        gen.load_state_dict(bad)
    bad = copy.deepcopy(saved["state"])
    bad["version"] = 3
    with pytest.raises(ValueError, match="v1–v2"):
        gen.load_state_dict(bad)


def test_load_state_dict_refuses_mismatches():
    gen = SkillGenerator(make_cfg(), 2, seed=20, device="cpu")
    state = gen.state_dict()
    other_dim = SkillGenerator(make_cfg(), 3, seed=20, device="cpu")
    with pytest.raises(ValueError, match="skill_dim"):
        other_dim.load_state_dict(state)
    other_size = SkillGenerator(make_cfg(population_size=5), 2, seed=20, device="cpu")
    with pytest.raises(ValueError, match="population"):
        other_size.load_state_dict(state)
    with pytest.raises(ValueError, match="format"):
        gen.load_state_dict({**state, "format": "nope"})
    broken = dict(state)
    del broken["rng"]
    with pytest.raises(ValueError):
        gen.load_state_dict(broken)


# ---- configuration --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "override",
    [
        {"trajectories_per_epoch": 1},
        {"trajectories_per_epoch": 16.0},
        {"gen_lr": 0.0},
        {"gen_lr": float("nan")},
        {"gen_steps": -1},
        {"gen_init_std": 0.6},
        {"gen_std_min": 0.6},
        {"gen_std_min": 0.0},
        {"gen_grad_clip": -1.0},
        {"gen_kl_weight": float("inf")},
        {"gen_conf_weight": -3.0},
        {"population_size": 1},
        {"population_size": True},
        {"stage_repeat": 0},
        {"dedup_threshold": -0.1},
        {"min_weight_factor": 1.5},
        {"kl_mode": "exact"},
        {"confidence_mode": "mean"},
        {"stage_rule": "paper"},
        {"fixed_stage_epochs": 0},
        {"explore_type": "SZN"},
    ],
)
def test_bad_generator_values_are_refused_by_the_config(override):
    # The config validates the generator's fields once, at the door; the generator reads them as they are.
    cfg = dataclasses.replace(make_config("cpu", "rsd", "pointmaze-large"), **override)
    with pytest.raises(ConfigError, match=next(iter(override))):
        validate(cfg)


def test_bad_arguments_raise_value_error():
    with pytest.raises(ValueError, match="skill_dim"):
        SkillGenerator(make_cfg(), 0, seed=0, device="cpu")
    with pytest.raises(ValueError, match="seed"):
        SkillGenerator(make_cfg(), 2, seed=-1, device="cpu")


def test_simple_namespace_config_works():
    cfg = types.SimpleNamespace(**vars(make_cfg(gen_steps=1)))
    gen = SkillGenerator(cfg, 2, seed=0, device="cpu")
    assert boundary_epochs(run_epochs(gen, 7)) == [6]


def test_one_generator_step_matches_the_loss_written_out_by_hand():
    gen = SkillGenerator(make_cfg(gen_steps=1, dedup_threshold=0.0), 2, seed=21, device="cpu")
    place_members(gen, [[0.3, -0.2]], sigma=0.2)
    run_epochs(gen, 3 + 6)  # stage length 3·2 = 6 ready epochs done: the next call is a boundary
    stage_states = gen.state_dict()["stage_states"].double()
    window = gen.population_members()
    recorder = Recorder(gen)
    _, info, stage_ended = gen.select_skills(True, recorder)
    assert info["stage_boundary"] == 1.0 and stage_ended and len(recorder.calls) == 1
    z = recorder.calls[0]["z"].double()

    mu = torch.zeros(2, dtype=torch.float64, requires_grad=True)
    rho = torch.full((2,), math.log(0.3), dtype=torch.float64, requires_grad=True)
    sigma = rho.exp()
    eps = torch.atanh(z) / 0.3  # the noise that produced z from the reset generator
    z_reparam = torch.tanh(mu + sigma * eps)
    log_q = reference_tanh_log_prob(z, mu, sigma)
    r = z[:, 0]
    r_hat = (r - r.mean()) / (r.std() + 1e-6)
    mixture = torch.distributions.MixtureSameFamily(
        torch.distributions.Categorical(probs=torch.ones(2, dtype=torch.float64) / 2),
        torch.distributions.Independent(
            torch.distributions.Normal(
                torch.tensor(np.array([m[2] for m in window])), torch.tensor(np.array([m[3] for m in window]))
            ),
            1,
        ),
    )
    log_p = mixture.log_prob(z_reparam)
    kl = log_p.exp() * (log_p - log_q)
    n = (len(stage_states) // 16) * 16
    chunks = reference_tanh_log_prob(stage_states[:n].reshape(-1, 16, 2), mu, sigma).view(16, -1)
    conf = chunks.max(dim=1)[0].clamp(max=0)
    loss = (-log_q * r_hat - 10.0 * kl).mean() - 3.0 * conf.mean()
    loss.backward()

    assert info["gen_loss"] == pytest.approx(loss.item(), rel=1e-4, abs=1e-4)
    assert info["gen_kl"] == pytest.approx(kl.mean().item(), rel=1e-4, abs=1e-5)
    assert info["gen_confidence"] == pytest.approx(conf.mean().item(), rel=1e-4, abs=1e-5)
    assert info["gen_log_q"] == pytest.approx(log_q.mean().item(), rel=1e-4, abs=1e-5)
    # Adam's first step moves each coordinate by lr against the sign of its gradient.
    mu_after, sigma_after = gen.generator_params()
    assert_allclose(mu_after.numpy(), -0.03 * np.sign(mu.grad.numpy()), atol=1e-5)
    assert_allclose(np.log(sigma_after.numpy()), math.log(0.3) - 0.03 * np.sign(rho.grad.numpy()), atol=1e-5)
