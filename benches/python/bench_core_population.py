"""Population.log_prob from Python vs torch MixtureSameFamily and a vectorised numpy mixture.

Sizes are RSD's: a full window of K = 20 components, batches of N = 1024 points, d = 2 and 4.
Everything runs in the same process and the same run, float64, medians over repeats, so the
ratios are comparable even on a noisy shared machine. Build with `maturin develop --release` first.

    python benches/python/bench_core_population.py
"""

from __future__ import annotations

import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(__file__))
from _timing import median_us  # noqa: E402

from rsd._core import Population  # noqa: E402

N = 1024
K = 20


def numpy_log_prob(z: np.ndarray, means: np.ndarray, stds: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The mixture log-density, vectorised over [N, K, d] with a stable logsumexp."""
    u = (z[:, None, :] - means[None]) / stds[None]
    comp = -0.5 * np.einsum("nkd,nkd->nk", u, u) - (np.log(stds).sum(-1) + 0.5 * z.shape[1] * np.log(2 * np.pi))
    a = comp + np.log(weights)
    m = a.max(axis=1, keepdims=True)
    return (m + np.log(np.exp(a - m).sum(axis=1, keepdims=True)))[:, 0]


def make_case(dim: int, seed: int = 0) -> tuple[Population, np.ndarray]:
    rng = np.random.default_rng(seed)
    pop = Population(dim, K)
    while len(pop) < K:
        pop.add(rng.uniform(-1, 1, dim), rng.uniform(0.1, 0.5, dim))
    pop.set_weights_from_scores(rng.standard_normal(K))
    return pop, rng.uniform(-1, 1, (N, dim))


def run() -> list[dict[str, object]]:
    rows: list[dict[str, object]] = []
    for dim in (2, 4):
        pop, z = make_case(dim)
        means, stds, weights = pop.means(), pop.stds(), pop.weights()
        dist = torch.distributions
        mixture = dist.MixtureSameFamily(
            dist.Categorical(probs=torch.from_numpy(weights)),
            dist.Independent(dist.Normal(torch.from_numpy(means), torch.from_numpy(stds)), 1),
        )
        zt = torch.from_numpy(z)
        with torch.inference_mode():
            expected = mixture.log_prob(zt).numpy()
        np.testing.assert_allclose(pop.log_prob(z), expected, rtol=1e-9)
        np.testing.assert_allclose(numpy_log_prob(z, means, stds, weights), expected, rtol=1e-9)

        ours = median_us(lambda: pop.log_prob(z))

        def torch_call() -> None:
            with torch.inference_mode():
                mixture.log_prob(zt)

        threads = torch.get_num_threads()
        refs = {f"torch MixtureSameFamily ({threads} threads)": median_us(torch_call)}
        # torch's intra-op pool degrades badly when other processes load the cores; one thread is the
        # fair, stable comparison (ours is single-threaded at this size too).
        torch.set_num_threads(1)
        try:
            refs["torch MixtureSameFamily (1 thread)"] = median_us(torch_call)
        finally:
            torch.set_num_threads(threads)
        refs["numpy vectorised"] = median_us(lambda: numpy_log_prob(z, means, stds, weights))
        for ref, ref_us in refs.items():
            rows.append(
                {
                    "op": f"log_prob N={N} K={K} d={dim}",
                    "ours_us": round(ours, 1),
                    "ref_us": round(ref_us, 1),
                    "ref": ref,
                    "ratio": round(ref_us / ours, 2),
                }
            )
    return rows


def main() -> None:
    rows = run()
    header = f"{'op':<28} {'ours µs':>9} {'ref µs':>9} {'ref/ours':>9}  ref"
    print(header)
    print("-" * len(header))
    for r in rows:
        print(f"{r['op']:<28} {r['ours_us']:>9} {r['ref_us']:>9} {r['ratio']:>9}  {r['ref']}")


if __name__ == "__main__":
    main()
