"""Particle sets: poses (N, 3) and weights kept in log space.

Weights live as log-weights so that a scan's likelihood (a product of 60 densities, easily
1e-100) never underflows; they are normalised by log-sum-exp after every update. A set whose
log-weights are all −inf has no normalisation: :func:`normalize_log_weights` reports it instead
of producing NaN, and the filter re-initialises (recovery).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.geometry import wrap_angle
from filters.maps import OccupancyGrid


def uniform_free_space(
    grid: OccupancyGrid, rng: np.random.Generator, n: int, clearance: float = 0.0
) -> NDArray[np.float64]:
    """``n`` poses uniform over the map's free space and uniform in heading (global localization)."""
    return grid.sample_free_poses(rng, n, clearance=clearance)


def gaussian_around(
    pose: ArrayLike, cov: ArrayLike, rng: np.random.Generator, n: int
) -> NDArray[np.float64]:
    """``n`` poses from N(pose, cov) with the heading wrapped (position tracking).

    ``cov`` is (3, 3), or (3,) for a diagonal of variances.
    """
    mean = np.asarray(pose, dtype=np.float64).reshape(-1)
    if mean.shape != (3,) or not np.all(np.isfinite(mean)):
        raise ValueError(f"pose must be a finite (x, y, theta), got {pose!r}")
    c = np.asarray(cov, dtype=np.float64)
    if c.shape == (3,):
        c = np.diag(c)
    if c.shape != (3, 3) or not np.all(np.isfinite(c)) or not np.allclose(c, c.T):
        raise ValueError(f"cov must be a finite symmetric (3, 3) matrix or (3,) variances, got shape {c.shape}")
    eigenvalues, eigenvectors = np.linalg.eigh(c)
    if eigenvalues.min() < -1e-12:
        raise ValueError("cov must be positive semi-definite")
    root = eigenvectors * np.sqrt(np.clip(eigenvalues, 0.0, None))
    poses = mean + rng.standard_normal((n, 3)) @ root.T
    poses[:, 2] = wrap_angle(poses[:, 2])
    return poses


def uniform_log_weights(n: int) -> NDArray[np.float64]:
    """Normalised log-weights of an unweighted set: log(1/n) each."""
    return np.full(n, -np.log(n), dtype=np.float64)


def normalize_log_weights(log_weights: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Shift log-weights so that Σ exp = 1; returns (normalised, log Σ exp of the input).

    If every entry is −inf (or NaN), the input is returned unchanged with log-sum −inf: the
    caller must recover, there is nothing to normalise.
    """
    finite = np.isfinite(log_weights)
    if finite.all():  # the usual case: the same sums without the masked copies
        peak = log_weights.max()
        log_sum = peak + np.log(np.exp(log_weights - peak).sum())
        return log_weights - log_sum, float(log_sum)
    if not finite.any():
        return log_weights, -np.inf
    peak = log_weights[finite].max()
    log_sum = peak + np.log(np.exp(log_weights[finite] - peak).sum())
    out = log_weights - log_sum
    out[~finite] = -np.inf  # NaN weights (a bug upstream) count as zero, never propagate
    return out, float(log_sum)


def weights_from_log(log_weights: NDArray[np.float64]) -> NDArray[np.float64]:
    """Normalised linear weights (sum 1) from log-weights (normalised or not)."""
    normalised, log_sum = normalize_log_weights(log_weights)
    if not np.isfinite(log_sum):
        return np.full(log_weights.shape[0], 1.0 / max(log_weights.shape[0], 1))
    return np.exp(normalised)


SUBNORMAL_LOG_WEIGHT = -700.0
"""Normalised log-weights below this (e^−700 ≈ 1e−304) give weight 0 in :func:`weights_and_ess`:
subnormal floats make every later sum over the weights many times slower."""


@numba.njit(cache=True)
def _weights_and_ess(log_weights, out):
    total = 0.0
    squares = 0.0
    for i in range(log_weights.shape[0]):
        lw = log_weights[i]
        w = math.exp(lw) if lw > SUBNORMAL_LOG_WEIGHT else 0.0
        out[i] = w
        total += w
        squares += w * w
    return total, squares


def weights_and_ess(log_weights: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
    """Linear weights of normalised log-weights (those below :data:`SUBNORMAL_LOG_WEIGHT` set to
    0) and the effective sample size (Σw)² / Σw², in one compiled pass."""
    out = np.empty(log_weights.shape[0])
    total, squares = _weights_and_ess(np.ascontiguousarray(log_weights, dtype=np.float64), out)
    return out, (total * total / squares if squares > 0.0 else 0.0)


def adaptive_tempering(
    log_weights: NDArray[np.float64], loglik: NDArray[np.float64], min_ess: float, tolerance: float = 1e-9,
    iterations: int = 60,
) -> float:
    """The largest s in [0, 1] such that the weights ``w·L^s`` keep an effective sample size of at
    least ``min_ess``: 1.0 when the full likelihood already does; otherwise the root of
    log N_eff(s) = log min_ess, bracketed and found by the Illinois variant of regula falsi, to
    ``tolerance`` in s (8–16 N_eff evaluations, where bisection took 31), from the
    feasible side. 0.0 when even the weights alone are below ``min_ess``.

    Why: a likelihood far sharper than the particles' spacing picks a few lucky particles and
    erases every hypothesis between them (particle deprivation — 400 particles spread over an
    office sit about a metre apart). Tempering it until the belief keeps ``min_ess`` particles'
    worth of diversity is progressive correction (Oudjane and Musso 2000), in effect a
    likelihood smoothed to the particles' resolution; once the belief concentrates, the full
    likelihood passes unchanged.
    """
    finite = np.isfinite(log_weights) & np.isfinite(loglik)
    if min_ess <= 0.0 or np.count_nonzero(finite) < 2:
        return 1.0
    base = log_weights[finite]
    ll = loglik[finite] - loglik[finite].max()
    log_target = math.log(min_ess)

    def gap(scale: float) -> float:  # log N_eff(scale) − log min_ess, decreasing in scale
        lw = base + scale * ll
        w = np.exp(lw - lw.max())
        # (w * w).sum(), not np.dot: BLAS splits a long dot product over its threads, and the
        # global start's 20,000 candidates would then be weighed differently on every core count
        return 2.0 * math.log(w.sum()) - math.log((w * w).sum()) - log_target

    high, gap_high = 1.0, gap(1.0)
    if gap_high >= 0.0:
        return 1.0
    low, gap_low = 0.0, gap(0.0)
    if gap_low < 0.0:
        return 0.0
    kept = 0  # which end the last step moved (+1 low, −1 high): Illinois halves the other's gap
    for _ in range(iterations):
        if high - low <= tolerance:
            break
        mid = (low * gap_high - high * gap_low) / (gap_high - gap_low)
        if not low < mid < high:
            mid = 0.5 * (low + high)
        gap_mid = gap(mid)
        if gap_mid >= 0.0:
            low, gap_low = mid, gap_mid
            if kept == 1:
                gap_high *= 0.5
            kept = 1
        else:
            high, gap_high = mid, gap_mid
            if kept == -1:
                gap_low *= 0.5
            kept = -1
        if abs(gap_mid) < 1e-12:
            break
    return low
