"""Method state round trip: identical outputs and an identical next update after load_state_dict."""

import io

import pytest
import torch
from _train_cfg import ACTION_DIM, OBS_DIM, SKILL_DIM, make_cfg, random_batch

from rsd.methods import METHODS, make_method


def build(name, seed):
    torch.manual_seed(seed)
    cfg = make_cfg(method=name, dads_alt_skills=10)
    return make_method(name, cfg, OBS_DIM, ACTION_DIM, SKILL_DIM, "cpu")


def through_bytes(state):
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=True)


@pytest.mark.parametrize("name", METHODS)
def test_round_trip_identical_outputs_and_next_update(name):
    method = build(name, seed=0)
    for i in range(3):
        method.update_representation(random_batch(seed=i))
    other = build(name, seed=99)
    other.load_state_dict(through_bytes(method.state_dict()))

    batch = random_batch(seed=20)
    assert torch.equal(method.represent(batch.obs), other.represent(batch.obs))
    torch.manual_seed(1)
    r1 = method.rewards(batch)
    torch.manual_seed(1)
    assert torch.equal(r1, other.rewards(batch))

    torch.manual_seed(2)
    m1 = method.update_representation(batch)
    torch.manual_seed(2)
    m2 = other.update_representation(batch)
    assert m1 == m2
    s1, s2 = method.state_dict(), other.state_dict()
    for key in s1["modules"]:
        for (k1, v1), (k2, v2) in zip(s1["modules"][key].items(), s2["modules"][key].items()):
            assert k1 == k2 and torch.equal(v1, v2)


def test_state_of_another_method_is_refused():
    rsd_state = build("rsd", 0).state_dict()
    with pytest.raises(ValueError, match="'rsd', not 'metra'"):
        build("metra", 0).load_state_dict(rsd_state)


def test_rsd_state_holds_lambda_and_both_optimisers():
    method = build("rsd", 0)
    method.update_representation(random_batch(seed=0))
    state = method.state_dict()
    assert set(state["optimizers"]) == {"phi", "dual"}
    assert "log" in state["modules"]["dual"]
    assert state["optimizers"]["dual"]["state"]  # Adam moments were saved
