"""Where the time of a stacked gradient step goes: batched products against everything else.

    python benches/python/bench_stacked_step_profile.py                 # RSD and METRA, N = 1, 4, 16
    python benches/python/bench_stacked_step_profile.py --quick         # tiny sizes (a smoke test)

Builds N seeds' networks at the cpu preset (pointmaze sizes), stacks them as `rsd sweep --vectorize` does
(`rsd.training.vectorised.StackedMethod` and `StackedSAC`) and runs their step on random minibatches, on one
thread. Prints, per method and N: ms per seed per step; the share of the step's time spent in the batched
products (``aten::bmm`` and ``aten::baddbmm``, from `torch.profiler`) and the rate they run at; and, once,
what one thread reaches on the same kind of product (a [N, 768, 256] × [N, 256, 256] `baddbmm`) and on one
large GEMM. When the products already run near that rate, a faster step has to come from the rest.
"""

from __future__ import annotations

import argparse
import time

import torch
from torch.profiler import ProfilerActivity, profile

from rsd.agent import build_agent
from rsd.batch import Batch
from rsd.config import make_config, resolve
from rsd.training.vectorised import SeedStream, StackedMethod, StackedSAC, stack_batches

OBS, ACTION, SKILL = 4, 2, 2


def gflops(fn, flop: float, repeats: int) -> float:
    fn()
    t = time.perf_counter()
    for _ in range(repeats):
        fn()
    return flop * repeats / (time.perf_counter() - t) / 1e9


def stacked_step(method: str, n: int, hidden: int, batch: int):
    cfg = resolve(make_config("cpu", method, "pointmaze-large", hidden_dim=hidden, batch_size=batch))
    agents = []
    for seed in range(n):
        torch.manual_seed(seed)
        agents.append(build_agent(cfg, OBS, ACTION, "cpu"))
    phi, sac = StackedMethod([a[0] for a in agents]), StackedSAC([a[1] for a in agents])
    streams = [SeedStream(torch.device("cpu")) for _ in range(n)]
    g = torch.Generator().manual_seed(0)
    batches = []
    for _ in range(n):
        z = torch.randn(batch, SKILL, generator=g)
        batches.append(Batch(obs=torch.randn(batch, OBS, generator=g), next_obs=torch.randn(batch, OBS, generator=g),
                             actions=torch.rand(batch, ACTION, generator=g) * 2 - 1, skills=z / z.norm(dim=-1, keepdim=True),
                             s0=torch.randn(batch, OBS, generator=g), dones=torch.zeros(batch)))
    b = stack_batches(batches)

    def step() -> None:
        m, rewards = phi.step(b, streams)
        m |= sac.step(b, rewards, streams)
        torch.stack([v.detach().float() for v in m.values()]).tolist()  # the per-step metrics transfer

    return step


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ns", default="1,4,16")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--quick", action="store_true")
    a = p.parse_args()
    hidden, batch = (32, 32) if a.quick else (256, 256)
    if a.quick:
        a.ns, a.steps = "1,2", 2
    torch.set_num_threads(1)
    big = torch.randn(2048, 2048)
    print(f"one thread: a 2048² GEMM runs at {gflops(lambda: big @ big, 2 * 2048**3, 2 if a.quick else 10):.0f} "
          f"GFLOP/s\n")
    print(f"| method | N | ms per seed per step | share in batched products | their GFLOP/s | "
          f"one [N, {3 * batch}, {hidden}] × [N, {hidden}, {hidden}] baddbmm alone, GFLOP/s |")
    print("|---|---|---|---|---|---|")
    for method in ("rsd", "metra"):
        for n in (int(v) for v in a.ns.split(",")):
            step = stacked_step(method, n, hidden, batch)
            for _ in range(3):
                step()
            t = time.perf_counter()
            for _ in range(a.steps):
                step()
            ms = 1000 * (time.perf_counter() - t) / a.steps / n
            with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
                for _ in range(a.steps):
                    step()
            events = prof.key_averages()
            total = sum(e.self_cpu_time_total for e in events)
            products = [e for e in events if e.key in ("aten::bmm", "aten::baddbmm")]
            product_us = sum(e.self_cpu_time_total for e in products)
            product_flops = sum(e.flops for e in products)
            x, w, bias = torch.randn(n, 3 * batch, hidden), torch.randn(n, hidden, hidden), torch.zeros(n, 1, hidden)
            alone = gflops(lambda: torch.baddbmm(bias, x, w), 2 * n * 3 * batch * hidden * hidden, 20 if a.quick else 200)
            print(f"| {method} | {n} | {ms:.2f} | {product_us / total:.0%} | {product_flops / product_us / 1e3:.0f} | "
                  f"{alone:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
