"""Updates transfer metrics to the host once per call and run φ once per batch (speed regression guards)."""

import pytest
import torch
from _train_cfg import ACTION_DIM, OBS_DIM, SKILL_DIM, make_cfg, random_batch

from rsd.methods import METHODS, make_method
from rsd.sac import SAC


@pytest.mark.parametrize("name", METHODS)
def test_one_host_transfer_per_update_call(name, monkeypatch):
    torch.manual_seed(0)
    cfg = make_cfg(method=name, dads_alt_skills=5)
    method = make_method(name, cfg, OBS_DIM, ACTION_DIM, SKILL_DIM, "cpu")
    sac = SAC(cfg, OBS_DIM, SKILL_DIM, ACTION_DIM, "cpu")
    batch = random_batch(seed=0)

    def forbidden(self, *args, **kwargs):
        raise AssertionError("host sync inside an update")

    transfers = []
    original_tolist = torch.Tensor.tolist

    def counting_tolist(self):
        transfers.append(self.numel())
        return original_tolist(self)

    for attr in ("item", "__bool__", "__float__", "__int__", "numpy"):
        monkeypatch.setattr(torch.Tensor, attr, forbidden)
    monkeypatch.setattr(torch.Tensor, "tolist", counting_tolist)

    method.update_representation(batch)
    rewards = method.rewards(batch)
    sac.update(batch, rewards)
    assert len(transfers) == 2  # one for the representation metrics, one for the SAC metrics


@pytest.mark.parametrize(
    "name,update_rows,reward_rows", [("rsd", 3, 2), ("metra", 2, 2), ("lsd", 2, 2), ("diayn", 1, 1)]
)
def test_phi_runs_once_per_call_on_the_concatenated_batch(name, update_rows, reward_rows):
    """RSD: [s, s′, s0] in one forward for the update and [s, s′] for the reward; METRA/LSD: [s, s′]; DIAYN: s′."""
    torch.manual_seed(0)
    method = make_method(name, make_cfg(method=name), OBS_DIM, ACTION_DIM, SKILL_DIM, "cpu")
    seen = []
    method.encoder.mean_net.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].shape[0]))
    batch = random_batch(n=32, seed=0)
    method.update_representation(batch)
    assert seen == [update_rows * 32]
    seen.clear()
    method.rewards(batch)
    assert seen == [reward_rows * 32]
