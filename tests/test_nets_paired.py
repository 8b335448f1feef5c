"""MLP.paired_forward / Encoder.mean_pair: φ(s′) − φ(s) that survives bf16 (rsd.nets)."""

import pytest
import torch

from rsd.nets import Encoder

OBS, OUT, ROWS = 29, 4, 512


def _encoder(width: int, scale: float = 3.0, spectral: bool = False) -> Encoder:
    torch.manual_seed(0)
    enc = Encoder(OBS, OUT, width, 2, spectral_norm=spectral)
    with torch.no_grad():  # a trained φ is large (|φ| ~ tens to T/2), a fresh one is not
        for p in enc.mean_net.parameters():
            p.mul_(scale)
    return enc


def _pairs(seed: int = 1) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    s = 5.0 * torch.randn(ROWS, OBS, generator=g)
    s_next = s + 0.02 * torch.randn(ROWS, OBS, generator=g)
    s0 = torch.randn(64, OBS, generator=g)
    return s, s_next, s0


def _reference_step(enc: Encoder, s: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
    ref = Encoder(OBS, OUT, enc.mean_net.hidden[0].out_features, 2).double()
    ref.load_state_dict(enc.state_dict())
    with torch.no_grad():
        return ref.mean(s_next.double()) - ref.mean(s.double())


def _median_rel_error(step: torch.Tensor, ref: torch.Tensor) -> float:
    return float(((step.detach().double() - ref).norm(dim=-1) / ref.norm(dim=-1)).median())


def test_outside_autocast_it_is_the_stacked_forward_bit_for_bit():
    enc = _encoder(64)
    s, s_next, s0 = _pairs()
    a, b, c = enc.mean_pair(s, s_next, s0)
    stacked = enc.mean(torch.cat([s, s_next, s0]))
    assert torch.equal(torch.cat([a, b, c]), stacked)


@pytest.mark.parametrize("width", [64, 256])
def test_under_bf16_the_step_keeps_its_relative_precision(width):
    enc = _encoder(width)
    s, s_next, _ = _pairs()
    ref = _reference_step(enc, s, s_next)
    assert float(ref.norm(dim=-1).median()) < 1.0  # a small step ...
    with torch.no_grad():
        assert float(enc.mean(s).norm(dim=-1).median()) > 20.0  # ... of a large φ
    with torch.autocast("cpu", dtype=torch.bfloat16):
        plain = enc.mean(torch.cat([s, s_next]))
        a, b = enc.mean_pair(s, s_next)
    plain_error = _median_rel_error(plain[ROWS:] - plain[:ROWS], ref)
    paired_error = _median_rel_error(b - a, ref)
    # measured: plain 0.9+ (the step is lost), paired 0.01-0.04
    assert plain_error > 0.3, plain_error
    assert paired_error < 0.08, paired_error
    assert a.dtype == b.dtype == torch.float32


def test_extra_rows_are_the_base_forward_of_those_rows():
    enc = _encoder(64)
    s, s_next, s0 = _pairs()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        a, b, c = enc.mean_pair(s, s_next, s0)
        a_only, b_only = enc.mean_pair(s, s_next)
        c_direct = enc.mean(s0)
    assert torch.equal(a, a_only) and torch.equal(b, b_only)
    torch.testing.assert_close(c, c_direct, rtol=0.02, atol=0.05)


def test_gradients_are_closer_to_fp32_than_the_plain_bf16_ones():
    """Per layer, the cosine between the bf16 and the fp32 gradient of a loss of φ(s′) − φ(s).

    Measured (width 128): output layer paired 1.00 vs plain 0.91; hidden layers paired ~0.5 vs plain ~0.3.
    The hidden-layer gradient of this loss is dominated by the relu units whose sign flips between s and s′,
    which a 0.4 % jitter of the base activation already reshuffles: in fp32, jittering s and s′ together by
    0.1 % / 0.4 % of |s| gives cosines of 0.7-0.8 / 0.3-0.4 with the unjittered gradient. bf16's rounding of the
    base is such a jitter; the paired form removes the rest of the error.
    """
    s, s_next, _ = _pairs()

    def grads(mode: str) -> list[torch.Tensor]:
        enc = _encoder(128)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=mode != "fp32"):
            if mode == "plain":
                y = enc.mean(torch.cat([s, s_next]))
                a, b = y[:ROWS], y[ROWS:]
            else:
                a, b = enc.mean_pair(s, s_next)
        torch.tanh((b - a).norm(dim=-1)).mean().backward()
        return [p.grad.flatten().double() for p in enc.mean_net.parameters()]

    def cosines(g: list[torch.Tensor], ref: list[torch.Tensor]) -> list[float]:
        return [float(torch.nn.functional.cosine_similarity(x, y, dim=0)) for x, y in zip(g, ref)]

    g32 = grads("fp32")
    paired, plain = cosines(grads("paired"), g32), cosines(grads("plain"), g32)
    out_weight = 4  # hidden W, b, W, b, then the output weight (its bias gets no gradient from a difference)
    assert paired[out_weight] > 0.99 > plain[out_weight], (paired, plain)
    hidden = range(4)
    assert sum(paired[i] for i in hidden) > sum(plain[i] for i in hidden) + 0.4, (paired, plain)


def test_paired_false_and_spectral_norm_take_the_plain_forward():
    s, s_next, _ = _pairs()
    enc = _encoder(64)
    spectral = _encoder(64, scale=1.0, spectral=True).eval()  # eval: no power-iteration side effect
    with torch.autocast("cpu", dtype=torch.bfloat16):
        a, b = enc.mean_pair(s, s_next, paired=False)
        plain = enc.mean(torch.cat([s, s_next]))
        sa, sb = spectral.mean_pair(s, s_next)
        splain = spectral.mean(torch.cat([s, s_next]))
    assert torch.equal(torch.cat([a, b]), plain)
    assert torch.equal(torch.cat([sa, sb]), splain)


def test_unequal_pair_rows_are_refused():
    enc = _encoder(16)
    with pytest.raises(ValueError, match="as many x as x_next rows"):
        enc.mean_pair(torch.zeros(3, OBS), torch.zeros(4, OBS))


# ---------------------------------------------------------------- which methods run φ paired


@pytest.mark.parametrize(
    "method, precision, overrides, expect_bf16, expect_paired",
    [
        ("rsd", "bf16", {}, True, True),
        ("metra", "bf16", {}, True, True),
        ("lsd", "bf16", {}, False, False),  # spectral norm: plain forward, so fp32 unless asked
        ("lsd", "bf16", {"bf16_representation": True}, True, False),
        ("diayn", "bf16", {}, False, False),
        ("rsd", "bf16", {"bf16_paired_phi": False}, False, False),
        ("rsd", "bf16", {"bf16_paired_phi": False, "bf16_representation": True}, True, False),
        ("rsd", "fp32", {}, False, True),  # paired requested, but outside autocast it is the plain forward
    ],
)
def test_methods_choose_the_representation_precision(method, precision, overrides, expect_bf16, expect_paired):
    from rsd.config import make_config, resolve
    from rsd.methods import make_method

    cfg = resolve(make_config("cpu", method, "pointmaze-large", precision=precision, hidden_dim=16, **overrides))
    m = make_method(method, cfg, OBS, 6, 2, "cpu")
    with m.autocast():
        assert torch.is_autocast_enabled("cpu") is expect_bf16
    assert m.paired() is expect_paired

