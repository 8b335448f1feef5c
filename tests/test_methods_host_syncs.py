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


def _transfers_in_one_updating_epoch(tmp_path, grad_steps: int, monkeypatch, group: bool) -> int:
    """Device→host transfers (tolist, item, numpy, float/bool of a tensor) during one epoch's gradient steps."""
    import dataclasses

    from rsd.storage.runlog import RunDir
    from rsd.training.timing import PartTimes
    from rsd.training.trainer import EPOCH_PARTS, open_trainer
    from rsd.training.vectorised import SeedGroup, SeedStream, check_group
    from tests._tiny_train import tiny_config

    cfg = tiny_config(tmp_path / str(grad_steps), "rsd", epochs=2, grad_steps_per_epoch=grad_steps)
    cfgs = check_group([dataclasses.replace(cfg, seed=s) for s in ((0, 1) if group else (0,))])
    trainers = [open_trainer(c, RunDir.create(c), resume=False, restart=False) for c in cfgs]
    streams = [SeedStream(t.device) for t in trainers]
    for t in trainers:
        t.collect_epoch(PartTimes(EPOCH_PARTS))
    counted = []
    for attr in ("tolist", "item", "numpy", "__float__", "__bool__", "__int__"):
        real = getattr(torch.Tensor, attr)

        def counting(self, *a, _real=real, **k):
            counted.append(1)
            return _real(self, *a, **k)

        monkeypatch.setattr(torch.Tensor, attr, counting)
    # A single run is a group of one: the same gradient phase, on the seed's own networks.
    SeedGroup(trainers, streams).gradient_phase(tuple(range(len(trainers))), PartTimes(EPOCH_PARTS))
    monkeypatch.undo()
    for t in trainers:
        t.collector.close()
    return len(counted)


@pytest.mark.parametrize("group", [False, True], ids=["single run", "seed group"])
def test_host_transfers_do_not_grow_with_the_gradient_steps(tmp_path, monkeypatch, group):
    """The metrics stay on the device during an epoch's gradient steps: a GPU is synchronised once an epoch (and a
    non-finite loss is still caught, at the end of the epoch), not twice a step."""
    few = _transfers_in_one_updating_epoch(tmp_path, 2, monkeypatch, group)
    many = _transfers_in_one_updating_epoch(tmp_path, 8, monkeypatch, group)
    assert few == many, (few, many)
    assert many <= 4, many
