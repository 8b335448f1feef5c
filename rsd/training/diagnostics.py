"""Per-epoch diagnostics that make a collapse or a uniform generator visible while a run trains.

* ``repr_extent``: RMS distance of the epoch's final-state representations (ψ for RSD, φ otherwise) from their
  mean — how far apart the skills end in representation space.
* ``repr_effective_rank``: exp(entropy) of the normalised singular values of those centred representations
  (Roy & Vetterli's effective rank): ≈1 when the skills end on one line (a collapsed seed), up to the skill
  dimension when they spread in every direction.
* ``population_weight_evenness`` (RSD): entropy of P_z's mixture weights over log(size); 1.0 = uniform
  weights, i.e. the regret-aware generator samples its members as a uniform window would.

Computed from the epoch's paths with no gradient and no random draw, so they never change training.

At RSD's stage boundaries the generator also reports ``regret_std`` (the spread of the regret over the
generator's skills) and ``regret_coverage_corr``: Spearman's ρ, over the members of the stage that just ended,
between each member's regret measured when the stage began and the new training cells per trajectory its
skills added during the stage (each collected skill credited to the member most likely to have drawn it).
Near +1 means the regret points the generator at the skills that then explore; near 0, that it does not
predict exploration (:meth:`rsd.methods.generator.SkillGenerator.regret_coverage_diagnostic`; its own random
stream, so it too leaves training unchanged).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def representation_spread(z: np.ndarray) -> dict[str, float]:
    """``repr_extent`` and ``repr_effective_rank`` of the rows of ``z`` [N, d] (NaN for fewer than 2 rows)."""
    z = np.asarray(z, np.float64)
    if z.ndim != 2 or len(z) < 2:
        return {"repr_extent": math.nan, "repr_effective_rank": math.nan}
    centred = z - z.mean(axis=0)
    extent = float(np.sqrt((centred**2).sum(axis=1).mean()))
    s = np.linalg.svd(centred, compute_uv=False)
    if s.sum() <= 0:
        return {"repr_extent": extent, "repr_effective_rank": 0.0}
    p = s / s.sum()
    p = p[p > 0]
    return {"repr_extent": extent, "repr_effective_rank": float(np.exp(-(p * np.log(p)).sum()))}


def weight_evenness(weights: Sequence[float]) -> float:
    """Entropy of the normalised ``weights`` over log(len): 1.0 for uniform weights; NaN for fewer than 2."""
    w = np.asarray(weights, np.float64)
    if len(w) < 2 or not np.isfinite(w).all() or w.sum() <= 0:
        return math.nan
    p = w / w.sum()
    p = p[p > 0]
    return float(-(p * np.log(p)).sum() / math.log(len(w)))
