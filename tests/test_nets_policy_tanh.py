"""rsd.nets.policy_tanh: the policy trunk's tanh, computed in fp32 for bf16 CPU tensors — same bits, same grads."""

import numpy as np
import torch

from rsd.batch import Batch
from rsd.config import make_config, resolve
from rsd.nets import policy_tanh
from rsd.sac import SAC


def test_every_finite_bf16_value_gives_the_bits_of_torch_tanh():
    x = torch.arange(-32768, 32768, dtype=torch.int32).to(torch.int16).view(torch.bfloat16)
    x = x[torch.isfinite(x.float())]
    assert torch.equal(policy_tanh(x).view(torch.int16), torch.tanh(x).view(torch.int16))


def test_the_gradient_is_tanh_backward_of_the_same_output():
    g = torch.Generator().manual_seed(0)
    x = (3 * torch.randn(300, 257, generator=g)).bfloat16()
    upstream = torch.randn(300, 257, generator=g).bfloat16()
    grads = []
    for fn in (policy_tanh, torch.tanh):
        leaf = x.clone().requires_grad_(True)
        fn(leaf).backward(upstream)
        grads.append(leaf.grad)
    assert grads[0].dtype == torch.bfloat16
    assert torch.equal(grads[0], grads[1])


def test_fp32_takes_torch_tanh_unchanged():
    x = torch.randn(5, 7)
    assert torch.equal(policy_tanh(x), torch.tanh(x))


def test_bf16_sac_updates_are_bit_identical_to_torch_tanh():
    def run(activation):
        cfg = resolve(make_config("cpu", "metra", "pointmaze-large", precision="bf16", hidden_dim=32))
        torch.manual_seed(0)
        sac = SAC(cfg, 4, 2, 2, "cpu")
        sac.policy.net.activation = activation
        rng = np.random.default_rng(0)
        n = 64
        data = dict(obs=rng.normal(size=(n, 4)), next_obs=rng.normal(size=(n, 4)),
                    actions=rng.uniform(-1, 1, (n, 2)), skills=rng.normal(size=(n, 2)),
                    s0=rng.normal(size=(n, 4)), dones=np.zeros(n))
        batch = Batch.from_numpy(data, "cpu")
        rewards = torch.randn(n, generator=torch.Generator().manual_seed(1))
        for _ in range(10):
            sac.update(batch, rewards)
        return [p.detach().clone() for p in [*sac.policy.parameters(), *sac.q.parameters()]]

    ours, reference = run(policy_tanh), run(torch.tanh)
    assert all(torch.equal(a, b) for a, b in zip(ours, reference))
