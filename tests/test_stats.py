"""rsd.analysis.stats: the bootstrap interval of a mean and the exact paired sign-flip test, against hand counts."""

import itertools

import numpy as np
import pytest

from rsd.analysis import stats


def test_bootstrap_interval_brackets_the_mean_and_stays_within_the_values():
    values = [18.0, 35.0, 42.0, 30.0, 44.0]
    low, high = stats.bootstrap_mean_ci(values)
    assert min(values) <= low < np.mean(values) < high <= max(values)


def test_bootstrap_is_reproducible_and_narrows_with_more_seeds():
    rng = np.random.default_rng(1)
    few, many = rng.normal(40, 8, 4), rng.normal(40, 8, 64)
    assert stats.bootstrap_mean_ci(few) == stats.bootstrap_mean_ci(few)
    width = lambda ci: ci.high - ci.low  # noqa: E731
    assert width(stats.bootstrap_mean_ci(many)) < width(stats.bootstrap_mean_ci(few))


def test_bootstrap_of_one_value_is_undefined_and_constant_values_give_a_point():
    assert stats.bootstrap_mean_ci([3.0]) is None
    assert stats.bootstrap_mean_ci([5.0, 5.0, 5.0]) == (5.0, 5.0)


@pytest.mark.parametrize("bad", [[1.0, float("nan")], [float("inf"), 2.0]])
def test_non_finite_values_are_refused(bad):
    with pytest.raises(ValueError, match="finite"):
        stats.bootstrap_mean_ci(bad)


def test_exact_sign_flip_p_matches_a_hand_enumeration():
    d = np.array([3.0, 5.0, -1.0, 4.0])
    observed = abs(d.mean())
    count = sum(abs(np.dot(s, d)) / 4 >= observed for s in itertools.product((1, -1), repeat=4))
    assert stats.sign_flip_p_value(d) == pytest.approx(count / 16)


def test_all_same_sign_gives_the_smallest_p_the_seed_count_allows():
    # Two-sided: the observed pattern and its mirror image out of 2ⁿ.
    assert stats.sign_flip_p_value([1.0, 2.0, 3.0]) == pytest.approx(2 / 8)
    assert stats.sign_flip_p_value([1.0, 2.0, 3.0, 4.0, 5.0]) == pytest.approx(2 / 32)
    assert stats.sign_flip_p_value([1.0] * 6) == pytest.approx(2 / 64)


def test_many_pairs_use_monte_carlo_and_detect_a_clear_shift():
    rng = np.random.default_rng(0)
    shifted = rng.normal(2.0, 1.0, 40)
    null = rng.normal(0.0, 1.0, 40)
    assert stats.sign_flip_p_value(shifted) < 0.001
    assert stats.sign_flip_p_value(null) > 0.05


def test_paired_test_reports_difference_interval_wins_and_losses():
    a, b = [42.0, 18.0, 35.0, 40.0], [40.0, 42.0, 51.0, 39.0]
    test = stats.paired_test(a, b)
    assert test.n_pairs == 4 and test.wins == 2 and test.losses == 2
    assert test.mean_diff == pytest.approx(np.mean(np.subtract(a, b)))
    assert test.ci_low <= test.mean_diff <= test.ci_high
    assert 0.0 < test.p_value <= 1.0


def test_paired_test_needs_matching_seeds():
    with pytest.raises(ValueError, match="pair up"):
        stats.paired_test([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="at least one"):
        stats.paired_test([], [])
