"""Resampling: the low-variance sampler, KLD-sampling, and augmented MCL's recovery bookkeeping.

* :func:`low_variance_sampler` (Probabilistic Robotics Table 4.4): one random offset, N evenly
  spaced pointers into the cumulative weights. Each particle i is copied ⌊N·w_i⌋ or ⌈N·w_i⌉
  times — the smallest possible resampling noise — in O(N) (one merge of the sorted pointers
  with the cumulative weights, compiled), not the O(N²) of nav2's loop.
* :func:`kld_sampling` (Fox 2003): draw samples until their number exceeds the KL bound
  n(k) = (k − 1)/(2ε) · (1 − 2/(9(k − 1)) + √(2/(9(k − 1)))·z_{1−δ})³ for the k histogram bins
  (x, y, θ) they occupy, within [n_min, n_max]. Vectorised: draw n_max candidates at once, count
  the distinct bins of every prefix with one sort, keep the shortest prefix that satisfies the
  bound. A spread belief occupies many bins → many samples; a concentrated one few.
* :func:`augmented_mcl` (Table 8.3): short- and long-term averages of the measurement
  likelihood; when the short-term one falls below the long-term one (a kidnapping, a wrong
  convergence), a fraction max(0, 1 − w_fast / w_slow) of the resampled particles is replaced by
  poses drawn uniformly from free space. Kept in log space: scan likelihoods are ~e^−100.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numba
import numpy as np
from numpy.typing import NDArray

from filters.mcl.estimates import bin_keys


def low_variance_sampler(
    weights: NDArray[np.float64], rng: np.random.Generator, n: int | None = None
) -> NDArray[np.intp]:
    """Indices of ``n`` (default: as many as weights) systematically resampled particles."""
    m = weights.shape[0]
    n = m if n is None else int(n)
    cumulative = np.cumsum(weights, dtype=np.float64)
    total = cumulative[-1]
    if not (total > 0.0 and math.isfinite(total)):
        raise ValueError("low_variance_sampler: weights must have a positive finite sum")
    out = np.empty(n, dtype=np.intp)
    _systematic_indices(cumulative, rng.random(), total / n, out)
    return out


@numba.njit(cache=True)
def _systematic_indices(cumulative, offset, step, out):
    """out[j] = the first i with cumulative[i] > (offset + j)·step (capped at the last index):
    the pointers are sorted, so one merge pass, O(N + M)."""
    m = cumulative.shape[0]
    i = 0
    for j in range(out.shape[0]):
        pointer = (offset + j) * step
        while i < m - 1 and cumulative[i] <= pointer:
            i += 1
        out[j] = i


def kld_bound(k: NDArray[np.int64] | int, epsilon: float, delta: float) -> NDArray[np.float64]:
    """Fox's sample-size bound for ``k`` occupied bins (Wilson–Hilferty approximation of χ²)."""
    z = NormalDist().inv_cdf(1.0 - delta)
    k1 = np.maximum(np.asarray(k, dtype=np.float64) - 1.0, 0.0)
    safe = np.where(k1 > 0, k1, 1.0)
    a = 2.0 / (9.0 * safe)
    n = safe / (2.0 * epsilon) * (1.0 - a + np.sqrt(a) * z) ** 3
    return np.where(k1 > 0, n, 0.0)


def kld_sampling(
    poses: NDArray[np.float64],
    weights: NDArray[np.float64],
    rng: np.random.Generator,
    n_min: int,
    n_max: int,
    epsilon: float = 0.05,
    delta: float = 0.01,
    bin_xy: float = 0.5,
    bin_theta: float = math.radians(10.0),
) -> NDArray[np.intp]:
    """Indices of an adaptively sized sample (between ``n_min`` and ``n_max``) from the weights."""
    cumulative = np.cumsum(weights, dtype=np.float64)
    draws = np.minimum(np.searchsorted(cumulative, rng.random(n_max) * cumulative[-1], side="right"),
                       weights.shape[0] - 1)
    keys = bin_keys(poses[draws], bin_xy, bin_theta)
    _, first = np.unique(keys, return_index=True)
    is_new = np.zeros(n_max, dtype=bool)
    is_new[first] = True
    k = np.cumsum(is_new)                       # distinct bins among the first n draws
    n = np.arange(1, n_max + 1)
    enough = (n >= kld_bound(k, epsilon, delta)) & (n >= n_min)
    size = int(np.argmax(enough)) + 1 if enough.any() else n_max
    return draws[:size]


def augmented_mcl(
    log_w_slow: float, log_w_fast: float, log_w_avg: float, alpha_slow: float, alpha_fast: float
) -> tuple[float, float, float]:
    """One step of w_slow += α_slow(w_avg − w_slow), w_fast += α_fast(w_avg − w_fast), in logs.

    Returns (log w_slow, log w_fast, injection probability max(0, 1 − w_fast / w_slow)). Pass
    log w_slow = −inf before the first measurement: both averages then *start at* it. (amcl starts
    them at 0 and blends, which leaves w_fast/w_slow ≈ α_fast/α_slow = 100 and recovery off for
    the first ~1/α_slow updates.) Unlike amcl, the averages are not reset after an injection:
    resetting would make the collapsed likelihood the new normal and stop the recovery.
    """
    if not math.isfinite(log_w_avg):
        log_w_avg = -math.inf
    if not math.isfinite(log_w_slow):  # first measurement: start both averages at it
        return log_w_avg, log_w_avg, 0.0
    new_slow = float(np.logaddexp(math.log1p(-alpha_slow) + log_w_slow, math.log(alpha_slow) + log_w_avg))
    new_fast = float(np.logaddexp(math.log1p(-alpha_fast) + log_w_fast, math.log(alpha_fast) + log_w_avg))
    return new_slow, new_fast, injection_probability(new_slow, new_fast)


def injection_probability(log_w_slow: float, log_w_fast: float) -> float:
    """max(0, 1 − w_fast / w_slow); 0 before any measurement."""
    if not math.isfinite(log_w_slow):
        return 0.0
    return max(0.0, 1.0 - math.exp(min(log_w_fast - log_w_slow, 0.0)))
