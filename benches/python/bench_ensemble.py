"""N seeds' networks stepped one after another vs stacked into one ensemble (rsd.ensemble), on one thread.

    python benches/python/bench_ensemble.py                 # N = 1, 2, 4, 8, 16, the cpu preset's sizes
    python benches/python/bench_ensemble.py --quick         # N = 1, 2 and a few steps (a smoke test)

The workload of one seed's gradient step, without the losses' own arithmetic: four MLPs of 2×256 (two
critics on obs+skill+action, the policy on obs+skill, φ on obs), each forward + backward + Adam on a batch of
256, pointmaze sizes (obs 4, action 2, skill 2). "separate" steps N such sets in a loop; "ensemble" steps one
set of four EnsembleMLPs over [N, 256, ·]; "vmap" keeps the single run's MLPs and maps their own forward over
the seeds with torch.func (``stack_module_state`` + ``vmap(functional_call)``: the other way to write an update
once and run it for N seeds), Adam over the stacked parameters. Prints ms per seed per step (medians of
interleaved rounds) and the ratios separate / ensemble and separate / vmap (> 1: faster than separate).
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time

import torch
from torch import nn

from rsd.ensemble import EnsembleMLP
from rsd.nets import MLP
from rsd.optim import adam

OBS, ACTION, SKILL, HIDDEN, BATCH = 4, 2, 2, 256, 256
#: (input, output) of the four networks of a step: Q1, Q2, π (mean and log-std), φ
SHAPES = [(OBS + SKILL + ACTION, 1), (OBS + SKILL + ACTION, 1), (OBS + SKILL, 2 * ACTION), (OBS, SKILL)]


def separate_step(n: int):
    nets = [[MLP(i, o, HIDDEN, 2, torch.relu, nn.init.xavier_uniform_, None) for i, o in SHAPES] for _ in range(n)]
    opts = [[adam(net.parameters(), 1e-4) for net in seed] for seed in nets]
    xs = [[torch.randn(BATCH, i) for i, _ in SHAPES] for _ in range(n)]

    def step() -> None:
        for seed, opt, x in zip(nets, opts, xs):
            for net, o, xi in zip(seed, opt, x):
                o.zero_grad(set_to_none=True)
                net(xi).square().mean().backward()
                o.step()
    return step


def ensemble_step(n: int):
    nets = [EnsembleMLP(n, [i, HIDDEN, HIDDEN, o]) for i, o in SHAPES]
    opts = [adam(net.parameters(), 1e-4) for net in nets]
    xs = [torch.randn(n, BATCH, i) for i, _ in SHAPES]

    def step() -> None:
        for net, o, x in zip(nets, opts, xs):
            o.zero_grad(set_to_none=True)
            net(x).square().mean(dim=(1, 2)).sum().backward()
            o.step()
    return step


def vmap_step(n: int):
    from torch.func import functional_call, stack_module_state, vmap

    members = [[MLP(i, o, HIDDEN, 2, torch.relu, nn.init.xavier_uniform_, None) for i, o in SHAPES] for _ in range(n)]
    stacks = []
    for k in range(len(SHAPES)):
        params, buffers = stack_module_state([seed[k] for seed in members])
        params = {name: p.detach().requires_grad_(True) for name, p in params.items()}
        template = copy.deepcopy(members[0][k]).to("meta")
        forward = vmap(lambda p, b, x, template=template: functional_call(template, (p, b), (x,)))
        stacks.append((params, buffers, forward, adam(list(params.values()), 1e-4)))
    xs = [torch.randn(n, BATCH, i) for i, _ in SHAPES]

    def step() -> None:
        for (params, buffers, forward, o), x in zip(stacks, xs):
            o.zero_grad(set_to_none=True)
            forward(params, buffers, x).square().mean(dim=(1, 2)).sum().backward()
            o.step()
    return step


def time_ms(step, steps: int) -> float:
    step()
    t = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - t) / steps * 1e3


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="N = 1, 2 and few steps (seconds)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved timing rounds per N (default 5)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    sizes, steps, rounds = ((1, 2), 3, 2) if args.quick else ((1, 2, 4, 8, 16), 10, args.rounds)
    print(f"torch {torch.__version__}, 1 thread, 4 MLPs of 2×{HIDDEN}, batch {BATCH}, {rounds} rounds of {steps} steps")
    print()
    print("| N | separate ms / seed / step | ensemble ms / seed / step | separate / ensemble | vmap ms / seed / step "
          "| separate / vmap |")
    print("|---|---|---|---|---|---|")
    for n in sizes:
        sep, ens, vm = separate_step(n), ensemble_step(n), vmap_step(n)
        a, b, c = [], [], []
        for _ in range(rounds):
            a.append(time_ms(sep, steps) / n)
            b.append(time_ms(ens, steps) / n)
            c.append(time_ms(vm, steps) / n)
        ms_sep, ms_ens, ms_vm = statistics.median(a), statistics.median(b), statistics.median(c)
        print(f"| {n} | {ms_sep:.2f} | {ms_ens:.2f} | {ms_sep / ms_ens:.2f}× | {ms_vm:.2f} | {ms_sep / ms_vm:.2f}× |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
