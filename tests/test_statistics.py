"""The report statistics against known values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from train.statistics import (
    empirical_quantile,
    mean_ci,
    median_ci,
    normal_quantile,
    sign_test,
    student_t_quantile,
    time_to_stay_below,
)

# two-sided 95 % critical values from the standard t table
T_TABLE = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 9: 2.262, 19: 2.093, 29: 2.045, 49: 2.010}


@pytest.mark.parametrize(("df", "value"), sorted(T_TABLE.items()))
def test_t_quantiles_match_the_table(df, value):
    assert student_t_quantile(0.975, df) == pytest.approx(value, abs=6e-4)
    assert student_t_quantile(0.025, df) == pytest.approx(-value, abs=6e-4)


def test_normal_quantiles():
    assert normal_quantile(0.975) == pytest.approx(1.959964, abs=1e-6)
    assert normal_quantile(0.5) == pytest.approx(0.0, abs=1e-12)
    assert normal_quantile(1e-6) == pytest.approx(-4.753424, abs=1e-5)


def test_mean_ci_known_sample():
    ci = mean_ci([2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0])
    # mean 5, s = 2.138, t(0.975, 7) = 2.365
    assert ci.estimate == 5.0
    assert ci.high - ci.estimate == pytest.approx(2.365 * 2.13809 / math.sqrt(8), rel=1e-3)


def test_mean_ci_covers_the_true_mean_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    hits = sum(
        mean_ci(ci_sample).low <= 1.0 <= mean_ci(ci_sample).high for ci_sample in rng.normal(1.0, 2.0, (2000, 20))
    )
    assert 0.935 < hits / 2000 < 0.965


def test_median_ci_order_statistics():
    ci = median_ci(np.arange(1, 21))  # n = 20: the 6th and 15th values
    assert (ci.estimate, ci.low, ci.high) == (10.5, 6.0, 15.0)
    ci = median_ci(np.arange(1, 101))  # n = 100: the 40th and 61st values
    assert (ci.low, ci.high) == (40.0, 61.0)
    tiny = median_ci([3.0, 1.0])
    assert (tiny.low, tiny.high) == (1.0, 3.0)


def test_median_ci_coverage_on_a_skewed_distribution():
    rng = np.random.default_rng(1)
    true_median = math.log(2.0)
    hits = 0
    for sample in rng.exponential(1.0, (2000, 50)):
        ci = median_ci(sample)
        hits += ci.low <= true_median <= ci.high
    assert hits / 2000 >= 0.94


def test_median_ci_with_censored_runs():
    values = [5.0, 6.0, 7.0, math.inf, math.inf]
    ci = median_ci(values)
    assert ci.estimate == 7.0 and ci.high == math.inf
    assert median_ci([1.0, math.inf, math.inf]).estimate == math.inf


def test_empirical_quantile_is_an_order_statistic():
    x = [8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0]
    assert [empirical_quantile(x, q) for q in (0.125, 0.25, 0.5, 0.75, 1.0)] == [1.0, 2.0, 4.0, 6.0, 8.0]
    assert empirical_quantile(x, 0.26) == 3.0  # the next value as soon as the share is exceeded
    censored = [1.0, 2.0, math.inf, math.inf]
    assert empirical_quantile(censored, 0.5) == 2.0 and empirical_quantile(censored, 0.75) == math.inf
    rng = np.random.default_rng(0)
    big = rng.exponential(size=20_001)
    assert empirical_quantile(big, 0.75) == pytest.approx(math.log(4.0), rel=0.03)
    with pytest.raises(ValueError, match="q must be in"):
        empirical_quantile(x, 0.0)


def test_sign_test_known_values():
    assert sign_test(8, 2) == pytest.approx(2 * (1 + 10 + 45) / 1024)  # 2·P(Bin(10, ½) ≤ 2)
    assert sign_test(2, 8) == sign_test(8, 2)
    assert sign_test(5, 5) == 1.0 and sign_test(0, 0) == 1.0
    assert sign_test(0, 10) == pytest.approx(2 / 1024)
    with pytest.raises(ValueError, match="wins must be an integer"):
        sign_test(-1, 3)


def test_time_to_stay_below():
    t = np.arange(6.0)
    assert time_to_stay_below(t, [3, 0.4, 0.6, 0.3, 0.2, 0.1], 0.5) == 3.0
    assert time_to_stay_below(t, [0.1] * 6, 0.5) == 0.0
    assert time_to_stay_below(t, [0.1, 0.1, 0.1, 0.1, 0.1, 0.9], 0.5) == math.inf


def test_bad_samples():
    with pytest.raises(ValueError, match="at least one"):
        mean_ci([])
    with pytest.raises(ValueError, match="NaN"):
        median_ci([1.0, float("nan")])
    with pytest.raises(ValueError, match="infinite"):
        mean_ci([1.0, math.inf])


def test_t_cdf_exact_forms():
    from train.statistics import student_t_cdf

    for t in (-3.0, -0.5, 0.0, 1.2, 7.0):
        assert student_t_cdf(t, 1) == pytest.approx(0.5 + math.atan(t) / math.pi, abs=1e-12)
        assert student_t_cdf(t, 2) == pytest.approx(0.5 + t / (2 * math.sqrt(2 + t * t)), abs=1e-12)
        assert student_t_cdf(t, 7) + student_t_cdf(-t, 7) == pytest.approx(1.0, abs=1e-12)
    # a large df approaches the normal distribution
    assert student_t_cdf(1.959964, 100000) == pytest.approx(0.975, abs=1e-5)
