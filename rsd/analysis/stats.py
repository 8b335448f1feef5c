"""Small-sample statistics for comparing methods over seeds: a bootstrap interval and a paired test.

Skill-discovery comparisons have 3–10 seeds per method, so both tools here are chosen to be honest at
that size: the percentile bootstrap of the mean (a fixed resampling seed, so a table is reproducible) and
the paired sign-flip permutation test, which is exact (every one of the 2ⁿ sign patterns is enumerated for
n ≤ 16) and assumes only that, under "no difference", each seed's difference is as likely to be positive
as negative. numpy only; rsd.analysis applies them to CoverCoords tables.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

#: Resamples of the bootstrap; the interval's end points move by < 1 % of the std between seeds at 10 000.
BOOTSTRAP_RESAMPLES = 10_000
#: The bootstrap's own random seed: the same values give the same interval every time.
BOOTSTRAP_SEED = 0
#: Up to this many pairs the permutation test enumerates all 2ⁿ sign patterns (65 536 at 16).
EXACT_PAIRS_MAX = 16
#: Sign patterns drawn when there are more pairs than that.
PERMUTATION_SAMPLES = 100_000


class Interval(NamedTuple):
    low: float
    high: float


class PairedTest(NamedTuple):
    """A paired comparison a − b over matched seeds: mean difference, its bootstrap interval, the test's p."""

    n_pairs: int
    mean_diff: float
    ci_low: float
    ci_high: float
    p_value: float
    wins: int  # seeds on which a > b
    losses: int  # seeds on which a < b


def _finite(values: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: every value must be finite")
    return array


def bootstrap_mean_ci(values: Sequence[float] | np.ndarray, level: float = 0.95,
                      resamples: int = BOOTSTRAP_RESAMPLES, seed: int = BOOTSTRAP_SEED) -> Interval | None:
    """Percentile-bootstrap interval of the mean of ``values`` at ``level``; None for fewer than 2 values.

    With 2–5 values the interval is narrow compared with a t interval (the bootstrap cannot see beyond the
    observed values), which is why tables give n beside it.
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    array = _finite(values, "values")
    if array.size < 2:
        return None
    rng = np.random.default_rng(seed)
    means = array[rng.integers(0, array.size, size=(resamples, array.size))].mean(axis=1)
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(means, [tail, 1.0 - tail])
    return Interval(float(low), float(high))


def sign_flip_p_value(differences: Sequence[float] | np.ndarray, samples: int = PERMUTATION_SAMPLES,
                      seed: int = BOOTSTRAP_SEED) -> float:
    """Two-sided p of the paired permutation test of mean(differences) = 0.

    The statistic is |mean|; the null distribution flips the sign of each difference independently. Exact
    for up to EXACT_PAIRS_MAX differences, Monte Carlo (with the observed pattern counted) above that.
    """
    d = _finite(differences, "differences")
    if d.size == 0:
        raise ValueError("differences: need at least one pair")
    observed = abs(d.mean())
    # A tolerance so that sign patterns tying the observed statistic count as "as extreme" despite rounding.
    tol = 1e-12 * max(1.0, float(np.abs(d).max()))
    if d.size <= EXACT_PAIRS_MAX:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=d.size)))
        stats = np.abs(signs @ d) / d.size
        return float(np.mean(stats >= observed - tol))
    rng = np.random.default_rng(seed)
    signs = rng.choice((1.0, -1.0), size=(samples, d.size))
    stats = np.abs(signs @ d) / d.size
    return float((np.sum(stats >= observed - tol) + 1) / (samples + 1))


def paired_test(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray,
                level: float = 0.95) -> PairedTest:
    """Compare ``a`` and ``b`` measured on the same seeds (same order): a − b per seed."""
    xa, xb = _finite(a, "a"), _finite(b, "b")
    if xa.size != xb.size:
        raise ValueError(f"a and b must pair up seed by seed: {xa.size} vs {xb.size} values")
    if xa.size == 0:
        raise ValueError("need at least one seed measured for both")
    d = xa - xb
    interval = bootstrap_mean_ci(d, level)
    low, high = interval if interval is not None else (float("nan"), float("nan"))
    return PairedTest(
        n_pairs=int(d.size),
        mean_diff=float(d.mean()),
        ci_low=low,
        ci_high=high,
        p_value=sign_flip_p_value(d),
        wins=int(np.sum(d > 0)),
        losses=int(np.sum(d < 0)),
    )
