"""Summary statistics with confidence intervals, for the experiment and evaluation reports.

* the mean with Student's t interval (the paper's Figure 10 shows 95 % intervals of the mean);
* the median with the distribution-free order-statistic interval (the ranks whose binomial
  coverage is at least the level), which needs no assumption about the shape of, say, a
  time-to-localize distribution;
* the time until a curve first *stays* under a threshold, with runs that never get there kept
  as censored (infinite) rather than dropped, and those times restricted to a time limit (whose
  mean is the restricted mean time);
* the ratio of two paired means with a bootstrap interval over the pairs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Interval:
    estimate: float
    low: float
    high: float
    n: int

    def as_dict(self) -> dict[str, float | int]:
        return {"estimate": self.estimate, "low": self.low, "high": self.high, "n": self.n}


def _finite_sample(values: ArrayLike, what: str) -> NDArray[np.float64]:
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError(f"{what}: needs at least one value")
    if np.any(np.isnan(x)):
        raise ValueError(f"{what}: NaN in the sample")
    return x


def student_t_cdf(t: float, df: int) -> float:
    """P(T ≤ t) for Student's t with integer ``df``: the exact finite series of Abramowitz and
    Stegun 26.7.3–4 in θ = atan(t/√df)."""
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    theta = math.atan(abs(t) / math.sqrt(df))
    c2, sin = math.cos(theta) ** 2, math.sin(theta)
    if df % 2 == 1:
        term, total = math.cos(theta), 0.0
        for k in range(1, (df - 1) // 2 + 1):  # cos θ · (1, 2/3 cos²θ, 2·4/(3·5) cos⁴θ, …)
            total += term
            term *= c2 * (2 * k) / (2 * k + 1)
        a = 2.0 / math.pi * (theta + sin * total) if df > 1 else 2.0 * theta / math.pi
    else:
        term, total = 1.0, 0.0
        for k in range(1, df // 2 + 1):  # 1, ½ cos²θ, (1·3)/(2·4) cos⁴θ, …
            total += term
            term *= c2 * (2 * k - 1) / (2 * k)
        a = sin * total
    return 0.5 + math.copysign(0.5 * a, t)


def student_t_quantile(p: float, df: int) -> float:
    """Quantile of Student's t with integer ``df``, by bisection on the exact CDF."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must lie in (0, 1), got {p}")
    if df < 1:
        raise ValueError(f"df must be >= 1, got {df}")
    low, high = -1.0, 1.0
    while student_t_cdf(low, df) > p:
        low *= 2.0
    while student_t_cdf(high, df) < p:
        high *= 2.0
    for _ in range(200):
        mid = 0.5 * (low + high)
        if student_t_cdf(mid, df) < p:
            low = mid
        else:
            high = mid
        if high - low < 1e-12 * max(1.0, abs(mid)):
            break
    return 0.5 * (low + high)


def normal_quantile(p: float) -> float:
    """Standard normal quantile (Acklam's rational approximation refined by one Halley step)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"p must lie in (0, 1), got {p}")
    a = (
        -3.969683028665376e01,
        2.209460984245205e02,
        -2.759285104469687e02,
        1.383577518672690e02,
        -3.066479806614716e01,
        2.506628277459239e00,
    )
    b = (
        -5.447609879822406e01,
        1.615858368580409e02,
        -1.556989798598866e02,
        6.680131188771972e01,
        -1.328068155288572e01,
    )
    c = (
        -7.784894002430293e-03,
        -3.223964580411365e-01,
        -2.400758277161838e00,
        -2.549732539343734e00,
        4.374664141464968e00,
        2.938163982698783e00,
    )
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)
    if p < 0.02425:
        q = math.sqrt(-2 * math.log(p))
        x = (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / (
            (((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1
        )
    elif p > 1 - 0.02425:
        q = math.sqrt(-2 * math.log(1 - p))
        x = -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) / (
            (((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1
        )
    else:
        q = p - 0.5
        r = q * q
        x = (
            (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5])
            * q
            / (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1)
        )
    e = 0.5 * math.erfc(-x / math.sqrt(2)) - p
    u = e * math.sqrt(2 * math.pi) * math.exp(x * x / 2)
    return x - u / (1 + x * u / 2)


def mean_ci(values: ArrayLike, level: float = 0.95) -> Interval:
    """The mean and its Student-t confidence interval (a single value: a zero-width interval)."""
    x = _finite_sample(values, "mean_ci")
    if not np.all(np.isfinite(x)):
        raise ValueError("mean_ci: infinite values in the sample (use median_ci for censored data)")
    mean = float(x.mean())
    if x.size == 1:
        return Interval(mean, mean, mean, 1)
    half = student_t_quantile(0.5 + level / 2, x.size - 1) * float(x.std(ddof=1)) / math.sqrt(x.size)
    return Interval(mean, mean - half, mean + half, int(x.size))


def _binomial_cdf(k: int, n: int) -> float:
    """P(Bin(n, 1/2) <= k)."""
    return sum(math.comb(n, i) for i in range(0, k + 1)) / 2.0**n


def median_ci(values: ArrayLike, level: float = 0.95) -> Interval:
    """The sample median and the distribution-free interval between order statistics.

    The interval ``[x_(j), x_(n-1-j)]`` (sorted, 0-based) holds the true median with probability
    ``1 − 2·P(Bin(n, ½) ≤ j)``; the narrowest one whose coverage is at least ``level`` is
    returned (for n = 20 at 95 %: the 6th and 15th values). ``inf`` values (runs that never
    succeeded) are allowed: they sort last. A sample too small for the level gets its full range.
    """
    x = np.sort(_finite_sample(values, "median_ci"))
    n = int(x.size)
    middle = x[(n - 1) // 2 : n // 2 + 1]
    median = float(middle.mean()) if np.all(np.isfinite(middle)) else math.inf
    j = 0
    while j + 1 <= n - 2 - j and 1.0 - 2.0 * _binomial_cdf(j + 1, n) >= level:
        j += 1
    return Interval(median, float(x[j]), float(x[n - 1 - j]), n)


def sign_test(wins: int, losses: int) -> float:
    """Two-sided exact sign test: the probability, if either side were as likely to win each
    untied pair, of a split at least as uneven as ``wins`` : ``losses`` (ties are left out)."""
    for name, k in (("wins", wins), ("losses", losses)):
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise ValueError(f"sign_test: {name} must be an integer >= 0, got {k!r}")
    n = wins + losses
    if n == 0:
        return 1.0
    return min(1.0, 2.0 * _binomial_cdf(min(wins, losses), n))


def empirical_quantile(values: ArrayLike, q: float) -> float:
    """The sample's ``q``-quantile as an order statistic: the smallest value with at least a
    share ``q`` of the sample at or below it (the inverse of the empirical distribution
    function, Hyndman and Fan's type 1). No interpolation, so ``inf`` values (runs that never
    succeeded) are allowed: a quantile that falls among them is ``inf``."""
    if not (isinstance(q, (int, float)) and 0.0 < q <= 1.0):
        raise ValueError(f"empirical_quantile: q must be in (0, 1], got {q!r}")
    x = np.sort(_finite_sample(values, "empirical_quantile"))
    return float(x[max(math.ceil(q * x.size) - 1, 0)])


def time_to_stay_below(times: ArrayLike, values: ArrayLike, threshold: float) -> float:
    """The first time from which ``values`` stay below ``threshold`` to the end; ``inf`` if the
    last value is not below it (the run never settled)."""
    t = np.asarray(times, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if t.shape != v.shape or t.ndim != 1 or t.size == 0:
        raise ValueError(f"times and values must be equal-length 1-D arrays, got {t.shape} and {v.shape}")
    above = np.nonzero(~(v < threshold))[0]
    if above.size == 0:
        return float(t[0])
    last_above = int(above[-1])
    return math.inf if last_above == t.size - 1 else float(t[last_above + 1])


def restricted_times(times: ArrayLike, limit: float) -> NDArray[np.float64]:
    """Times to an event with the runs that never got there (``inf``) or got there late counted
    at ``limit``: the sample whose mean is the restricted mean time up to ``limit``."""
    if not (math.isfinite(limit) and limit > 0):
        raise ValueError(f"restricted_times: limit must be a positive number, got {limit!r}")
    x = _finite_sample(times, "restricted_times")
    if np.any(x < 0):
        raise ValueError("restricted_times: negative times in the sample")
    return np.minimum(x, float(limit))


def paired_ratio_of_means(
    numerator: ArrayLike, denominator: ArrayLike, level: float = 0.95, resamples: int = 2000, seed: int = 0
) -> Interval:
    """mean(numerator) / mean(denominator) over paired samples (element k of each from the same
    seed), with the percentile interval of a bootstrap that resamples the pairs, from a fixed
    ``seed`` so that a report is reproducible. The estimate is NaN when the denominator's mean
    is zero; resamples with a zero denominator count as infinite."""
    a = _finite_sample(numerator, "paired_ratio_of_means")
    b = _finite_sample(denominator, "paired_ratio_of_means")
    if a.shape != b.shape:
        raise ValueError(f"paired_ratio_of_means: the samples must pair up, got {a.size} and {b.size} values")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("paired_ratio_of_means: infinite values (restrict the times first)")
    if not 0.0 < level < 1.0:
        raise ValueError(f"paired_ratio_of_means: level must lie in (0, 1), got {level!r}")
    if resamples < 1:
        raise ValueError(f"paired_ratio_of_means: resamples must be >= 1, got {resamples!r}")
    estimate = float(a.mean() / b.mean()) if b.mean() != 0 else math.nan
    picks = np.random.default_rng(seed).integers(0, a.size, size=(resamples, a.size))
    top, bottom = a[picks].mean(axis=1), b[picks].mean(axis=1)
    ratios = np.full(resamples, math.inf)
    defined = bottom != 0
    ratios[defined] = top[defined] / bottom[defined]
    low, high = np.quantile(ratios, [0.5 - level / 2, 0.5 + level / 2], method="inverted_cdf")
    return Interval(estimate, float(low), float(high), int(a.size))
