"""What the belief says: mean, covariance, effective sample size, the paper's error, entropy, raster.

Entropy estimator. The belief is a weighted particle set; its differential entropy is estimated
from a weighted histogram over (x, y, θ) bins of size Δxy × Δxy × Δθ (default 0.25 m × 0.25 m ×
15°), anchored at x = y = 0 and θ = −π: the piecewise-constant density p_k / V on bin k
(probability mass p_k, volume V = Δxy²·Δθ) has entropy

    H = −Σ_k p_k log(p_k / V) = −Σ_k p_k log p_k + log V     (nats; units m²·rad inside the log).

A uniform belief over a free area A (all headings) gives log(2π·A); a belief concentrated in one
bin gives log V (about −3.0 with the defaults): so the entropy drop from global uncertainty to a
localized robot is bounded and comparable across maps. Δθ is rounded so that the bins tile the
circle. The histogram counts with one ``np.unique``-free ``np.bincount`` over dense bin indices.
Like every plug-in estimator it is biased low by about (K − 1)/(2N) for K occupied bins.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.geometry import mod_two_pi, wrap_angle


def weighted_mean(poses: NDArray[np.float64], weights: NDArray[np.float64]) -> NDArray[np.float64]:
    """Weighted mean pose; the heading is the circular mean (atan2 of the mean unit vector)."""
    w = weights / weights.sum()
    out = np.empty(3)
    out[0] = w @ poses[:, 0]
    out[1] = w @ poses[:, 1]
    out[2] = math.atan2(w @ np.sin(poses[:, 2]), w @ np.cos(poses[:, 2]))
    return out


def weighted_covariance(
    poses: NDArray[np.float64], weights: NDArray[np.float64], mean: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """(3, 3) weighted covariance, heading residuals wrapped around the circular mean."""
    w = weights / weights.sum()
    m = weighted_mean(poses, w) if mean is None else mean
    d = poses - m
    d[:, 2] = wrap_angle(d[:, 2])
    return (d * w[:, None]).T @ d


def effective_sample_size(weights: NDArray[np.float64]) -> float:
    """N_eff = 1 / Σ w_i² for normalised weights (N for equal weights, 1 for a single one)."""
    w = weights / weights.sum()
    return float(1.0 / np.dot(w, w))


def sample_error(poses: NDArray[np.float64], weights: NDArray[np.float64], reference_xy: ArrayLike) -> float:
    """The paper's error: the (weighted) average distance of all samples from a reference
    position. For scoring only — the caller brings the reference (e.g. the true position)."""
    ref = np.asarray(reference_xy, dtype=np.float64).reshape(-1)[:2]
    return float(_sample_error(np.ascontiguousarray(poses, dtype=np.float64),
                               np.ascontiguousarray(weights, dtype=np.float64), float(ref[0]), float(ref[1])))


@numba.njit(cache=True, error_model="numpy")
def _sample_error(poses, weights, ref_x, ref_y):  # pragma: no cover - compiled
    """Σ w·|p − ref| / Σ w in one pass, summed in particle order: no BLAS, whose dot product
    splits long vectors over threads and so changes the last bits with the thread count (an
    environment reports this every step)."""
    total = 0.0
    weighted = 0.0
    for i in range(poses.shape[0]):
        w = weights[i]
        total += w
        weighted += w * math.hypot(poses[i, 0] - ref_x, poses[i, 1] - ref_y)
    return weighted / total


def _theta_bins(bin_theta: float) -> int:
    return max(1, round(2.0 * math.pi / bin_theta))


def _bin_indices(poses: NDArray[np.float64], bin_xy: float, bin_theta: float) -> tuple[NDArray[np.int64], ...]:
    n_theta = _theta_bins(bin_theta)
    ix = np.floor(poses[:, 0] / bin_xy).astype(np.int64)
    iy = np.floor(poses[:, 1] / bin_xy).astype(np.int64)
    it = np.floor(np.mod(poses[:, 2] + math.pi, 2.0 * math.pi) * (n_theta / (2.0 * math.pi))).astype(np.int64)
    return ix, iy, np.minimum(it, n_theta - 1)


def bin_keys(poses: NDArray[np.float64], bin_xy: float, bin_theta: float) -> NDArray[np.int64]:
    """A dense non-negative integer per (x, y, θ) bin (same key ⇔ same bin) for this set of poses."""
    n_theta = _theta_bins(bin_theta)
    ix, iy, it = _bin_indices(poses, bin_xy, bin_theta)
    if ix.size == 0:
        return ix
    ix = ix - ix.min()
    iy = iy - iy.min()
    ny = int(iy.max()) + 1
    return (ix * ny + iy) * n_theta + it


def belief_entropy(
    poses: NDArray[np.float64],
    weights: NDArray[np.float64],
    bin_xy: float = 0.25,
    bin_theta: float = math.radians(15.0),
) -> float:
    """Differential entropy (nats) of the belief by the weighted histogram of the module docstring."""
    keys = bin_keys(poses, bin_xy, bin_theta)
    mass = np.bincount(keys, weights=weights / weights.sum())
    p = mass[mass > 0.0]
    volume = bin_xy * bin_xy * (2.0 * math.pi / _theta_bins(bin_theta))
    return float(-(p @ np.log(p)) + math.log(volume))


def belief_raster(
    poses: NDArray[np.float64],
    weights: NDArray[np.float64],
    origin: tuple[float, float],
    size: tuple[float, float],
    shape: tuple[int, int],
    n_headings: int = 1,
) -> NDArray[np.float32]:
    """(n_headings, H, W) particle mass over a fixed grid covering ``size`` = (width, height) m
    from ``origin``; heading channel k covers θ ∈ [−π + 2πk/K, −π + 2π(k+1)/K). Mass of
    particles outside the grid is dropped, so the raster sums to ≤ 1."""
    height, width = int(shape[0]), int(shape[1])
    w = weights / weights.sum()
    col = np.floor((poses[:, 0] - origin[0]) * (width / size[0])).astype(np.int64)
    row = np.floor((poses[:, 1] - origin[1]) * (height / size[1])).astype(np.int64)
    k = np.floor(np.mod(poses[:, 2] + math.pi, 2.0 * math.pi) * (n_headings / (2.0 * math.pi))).astype(np.int64)
    k = np.minimum(k, n_headings - 1)
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    flat = (k[inside] * height + row[inside]) * width + col[inside]
    mass = np.bincount(flat, weights=w[inside], minlength=n_headings * height * width)
    return mass.reshape(n_headings, height, width).astype(np.float32)


# ---------------------------------------------------------------------- fused per-step summary
class BeliefSummary(NamedTuple):
    """What an environment reads of the belief every step: the weighted mean pose, its (3, 3)
    covariance, the histogram entropy (nats) and the effective sample size."""

    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    entropy: float
    ess: float


@numba.njit(cache=True)
def _belief_summary(poses, w, bin_xy, n_theta, mean, cov):  # pragma: no cover - compiled
    """The bodies of weighted_mean, weighted_covariance, belief_entropy and
    effective_sample_size over normalised weights ``w``, fused into one compiled call: each of
    those is a dozen small numpy calls on 400 particles, and their Python overhead, not their
    arithmetic, was the cost. Returns (Σ w·(−log p) over occupied bins, Σ w²).
    Each bin's mass is summed in particle order, as ``np.bincount`` does (:func:`_bin_masses`),
    and the bins' terms in the order of their keys, as the bincount lists them."""
    n = poses.shape[0]
    two_pi = 2.0 * math.pi
    sx = 0.0
    sy = 0.0
    ss = 0.0
    sc = 0.0
    squares = 0.0
    for i in range(n):
        sx += w[i] * poses[i, 0]
        sy += w[i] * poses[i, 1]
        ss += w[i] * math.sin(poses[i, 2])
        sc += w[i] * math.cos(poses[i, 2])
        squares += w[i] * w[i]
    mean[0] = sx
    mean[1] = sy
    mean[2] = math.atan2(ss, sc)
    for a in range(3):
        for b in range(3):
            cov[a, b] = 0.0
    for i in range(n):
        dx = poses[i, 0] - mean[0]
        dy = poses[i, 1] - mean[1]
        dt = math.pi - mod_two_pi(math.pi - (poses[i, 2] - mean[2]))  # geometry.wrap_angle
        cov[0, 0] += w[i] * dx * dx
        cov[0, 1] += w[i] * dx * dy
        cov[0, 2] += w[i] * dx * dt
        cov[1, 1] += w[i] * dy * dy
        cov[1, 2] += w[i] * dy * dt
        cov[2, 2] += w[i] * dt * dt
    cov[1, 0] = cov[0, 1]
    cov[2, 0] = cov[0, 2]
    cov[2, 1] = cov[1, 2]
    # entropy: dense bin keys as in bin_keys, then the mass of each run of equal keys
    ix = np.empty(n, dtype=np.int64)
    iy = np.empty(n, dtype=np.int64)
    it = np.empty(n, dtype=np.int64)
    for i in range(n):
        ix[i] = math.floor(poses[i, 0] / bin_xy)
        iy[i] = math.floor(poses[i, 1] / bin_xy)
        it[i] = min(math.floor(mod_two_pi(poses[i, 2] + math.pi) * (n_theta / two_pi)), n_theta - 1)
    ny = iy.max() - iy.min() + 1
    keys = ((ix - ix.min()) * ny + (iy - iy.min())) * n_theta + it
    bins, masses = _bin_masses(keys, w)
    neg_p_log_p = 0.0
    for j in np.argsort(bins):
        mass = masses[j]
        if mass > 0.0:
            neg_p_log_p -= mass * math.log(mass)
    return neg_p_log_p, squares


@numba.njit(cache=True)
def _bin_masses(keys, w):  # pragma: no cover - compiled
    """The distinct non-negative ``keys`` and the sum of ``w`` over each, in particle order (as
    ``np.bincount`` sums), by open addressing: a converged belief has a handful of bins, and
    hashing 400 keys costs a fraction of sorting them."""
    n = keys.shape[0]
    size = 16
    while size < 2 * n:
        size *= 2
    bits = 0
    while (1 << bits) < size:
        bits += 1
    shift = np.uint64(64 - bits)
    mask = size - 1
    slot_key = np.full(size, -1, dtype=np.int64)
    slot_mass = np.zeros(size)
    slot_order = np.empty(n, dtype=np.int64)  # slots in the order their bin first appeared
    used = 0
    for i in range(n):
        key = keys[i]
        h = np.int64((np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> shift)
        while slot_key[h] != key and slot_key[h] != -1:
            h = (h + 1) & mask
        if slot_key[h] == -1:
            slot_key[h] = key
            slot_order[used] = h
            used += 1
        slot_mass[h] += w[i]
    bins = np.empty(used, dtype=np.int64)
    masses = np.empty(used)
    for j in range(used):
        bins[j] = slot_key[slot_order[j]]
        masses[j] = slot_mass[slot_order[j]]
    return bins, masses


def belief_summary(
    poses: NDArray[np.float64],
    weights: NDArray[np.float64],
    bin_xy: float = 0.25,
    bin_theta: float = math.radians(15.0),
) -> BeliefSummary:
    """:func:`weighted_mean`, :func:`weighted_covariance`, :func:`belief_entropy` and
    :func:`effective_sample_size` of one belief in one compiled pass (an environment's per-step
    read-out). The same formulas; sums run in particle order, so results can differ from the
    numpy functions' (BLAS, pairwise) sums in the last bits. Non-finite poses or an empty set
    go through the numpy functions."""
    p = np.ascontiguousarray(poses, dtype=np.float64)
    w = weights / weights.sum()
    if p.shape[0] == 0 or not np.isfinite(p).all():
        mean = weighted_mean(p, w)
        return BeliefSummary(mean, weighted_covariance(p, w, mean), belief_entropy(p, w, bin_xy, bin_theta),
                             effective_sample_size(w))
    n_theta = _theta_bins(bin_theta)
    mean = np.empty(3)
    cov = np.empty((3, 3))
    neg_p_log_p, squares = _belief_summary(p, np.ascontiguousarray(w), float(bin_xy), n_theta, mean, cov)
    volume = bin_xy * bin_xy * (2.0 * math.pi / n_theta)
    return BeliefSummary(mean, cov, float(neg_p_log_p + math.log(volume)), float(1.0 / squares))


@numba.njit(cache=True)
def _raster_uint8(poses, w, origin_x, origin_y, cols_per_m, rows_per_m, height, width, n_headings, out):
    """belief_raster's mass, then the observation's 255·sqrt(m / max m) rounding, in one pass
    over the particles and one over the cells they fall in — the numpy chain of the two was ~15
    calls per step over all (K, H, W) cells. The arithmetic is the numpy chain's, step by step
    (float64 mass summed in particle order as ``np.bincount``, then float32; an empty cell
    gives 0 either way), so ``out`` is bit-identical to it."""
    cells = n_headings * height * width
    mass = np.zeros(cells)
    touched = np.empty(poses.shape[0], dtype=np.int64)
    _raster_uint8_into(poses, w, origin_x, origin_y, cols_per_m, rows_per_m, height, width, n_headings,
                       out.reshape(cells), mass, touched)


@numba.njit(cache=True)
def _raster_uint8_into(poses, w, origin_x, origin_y, cols_per_m, rows_per_m, height, width, n_headings, flat,
                       mass, touched):  # pragma: no cover - compiled
    """:func:`_raster_uint8`'s two passes into ``flat`` (its first K·H·W cells), given ``mass``
    (K·H·W zeros) and ``touched`` (room for one cell per particle) as scratch; ``mass`` is left
    all zeros again, so that many rasters can share it."""
    cells = n_headings * height * width
    n_touched = 0
    for i in range(poses.shape[0]):
        x = (poses[i, 0] - origin_x) * cols_per_m
        y = (poses[i, 1] - origin_y) * rows_per_m
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(poses[i, 2])):
            continue
        col = math.floor(x)
        row = math.floor(y)
        if col < 0 or col >= width or row < 0 or row >= height:
            continue
        k = min(math.floor(mod_two_pi(poses[i, 2] + math.pi) * (n_headings / (2.0 * math.pi))), n_headings - 1)
        cell = (k * height + row) * width + col
        if mass[cell] == 0.0:
            touched[n_touched] = cell  # a cell may be listed twice (zero weights): harmless
            n_touched += 1
        mass[cell] += w[i]
    flat[:cells] = 0
    peak = np.float32(0.0)
    for j in range(n_touched):
        peak = max(peak, np.float32(mass[touched[j]]))
    if peak > 0:
        scale = np.float32(1.0 / np.float64(peak))
        for j in range(n_touched):
            cell = touched[j]
            flat[cell] = np.uint8(np.rint(np.sqrt(np.float32(mass[cell]) * scale) * np.float32(255.0)))
    for j in range(n_touched):
        mass[touched[j]] = 0.0


@numba.njit(cache=True)
def _rasters_uint8_batch(poses, w, offsets, origin_x, origin_y, cols_per_m, rows_per_m, height, width, n_headings,
                         out, rows):  # pragma: no cover - compiled
    """:func:`_raster_uint8` of many beliefs in one call: belief ``e`` is the rows
    ``offsets[e]:offsets[e + 1]`` of ``poses`` and ``w``; its cells go to the first K·H·W
    values of ``out[rows[e]]`` (``out``: (B, C·H·W) uint8)."""
    mass = np.zeros(n_headings * height * width)
    touched = np.empty(poses.shape[0], dtype=np.int64)
    for e in range(offsets.shape[0] - 1):
        a = offsets[e]
        b = offsets[e + 1]
        _raster_uint8_into(poses[a:b], w[a:b], origin_x, origin_y, cols_per_m, rows_per_m, height, width,
                           n_headings, out[rows[e]], mass, touched)


def belief_raster_uint8(
    poses: NDArray[np.float64],
    weights: NDArray[np.float64],
    origin: tuple[float, float],
    size: tuple[float, float],
    out: NDArray[np.uint8],
) -> None:
    """The observation's belief channels: :func:`belief_raster` (shape and headings from
    ``out``, (K, H, W) C-contiguous uint8) scaled to ``rint(255·sqrt(m / max m))``, 0 where the
    raster is empty, written into ``out``."""
    n_headings, height, width = out.shape
    w = weights / weights.sum()
    _raster_uint8(np.ascontiguousarray(poses, dtype=np.float64), np.ascontiguousarray(w, dtype=np.float64),
                  float(origin[0]), float(origin[1]), width / size[0], height / size[1], height, width,
                  n_headings, out)


def belief_rasters_uint8(
    poses: list[NDArray[np.float64]],
    weights: list[NDArray[np.float64]],
    origin: tuple[float, float],
    size: tuple[float, float],
    out: NDArray[np.uint8],
    rows: NDArray[np.intp],
    n_headings: int,
) -> None:
    """:func:`belief_raster_uint8` of many beliefs in one compiled call: belief ``e``'s K =
    ``n_headings`` channels go to ``out[rows[e], :K]`` (``out``: (B, C, H, W) C-contiguous
    uint8, C >= K), the other channels untouched; the same numbers, belief by belief."""
    if not poses:
        return
    _, _, height, width = out.shape
    offsets = np.zeros(len(poses) + 1, dtype=np.int64)
    for e, p in enumerate(poses):
        offsets[e + 1] = offsets[e] + p.shape[0]
    stacked = np.empty((int(offsets[-1]), 3))
    w = np.empty(int(offsets[-1]))
    for e, (p, weight) in enumerate(zip(poses, weights, strict=True)):
        a, b = offsets[e], offsets[e + 1]
        stacked[a:b] = p
        np.divide(weight, weight.sum(), out=w[a:b])
    _rasters_uint8_batch(stacked, w, offsets, float(origin[0]), float(origin[1]), width / size[0], height / size[1],
                         height, width, n_headings, out.reshape(out.shape[0], -1), np.asarray(rows, dtype=np.int64))


# ---------------------------------------------------------------------- cluster estimate
@numba.njit(cache=True)
def _label_bins(occupied: NDArray[np.bool_]) -> tuple[NDArray[np.int32], int]:
    """Connected components of the occupied bins of an (X, Y, Θ) histogram: 26-neighbourhood,
    x and y open, θ periodic. Returns (labels (−1 where empty), number of components)."""
    nx, ny, nt = occupied.shape
    labels = np.full((nx, ny, nt), -1, dtype=np.int32)
    stack = np.empty((nx * ny * nt, 3), dtype=np.int64)
    count = 0
    for i in range(nx):
        for j in range(ny):
            for k in range(nt):
                if not occupied[i, j, k] or labels[i, j, k] >= 0:
                    continue
                labels[i, j, k] = count
                top = 0
                stack[0, 0], stack[0, 1], stack[0, 2] = i, j, k
                top = 1
                while top > 0:
                    top -= 1
                    ci, cj, ck = stack[top, 0], stack[top, 1], stack[top, 2]
                    for di in range(-1, 2):
                        a = ci + di
                        if a < 0 or a >= nx:
                            continue
                        for dj in range(-1, 2):
                            b = cj + dj
                            if b < 0 or b >= ny:
                                continue
                            for dk in range(-1, 2):
                                c = (ck + dk) % nt
                                if occupied[a, b, c] and labels[a, b, c] < 0:
                                    labels[a, b, c] = count
                                    stack[top, 0], stack[top, 1], stack[top, 2] = a, b, c
                                    top += 1
                count += 1
    return labels, count


class ClusterEstimate(NamedTuple):
    """The heaviest cluster of the belief: its weighted mean pose (circular heading), (3, 3)
    covariance, the share of the belief mass it holds, and how many clusters there are."""

    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    mass: float
    n_clusters: int


def cluster_estimate(
    poses: NDArray[np.float64],
    weights: NDArray[np.float64],
    bin_xy: float = 0.5,
    bin_theta: float = math.radians(10.0),
) -> ClusterEstimate:
    """The mean of the heaviest connected cluster of a coarse (x, y, θ) histogram.

    The particles are binned (``bin_xy`` × ``bin_xy`` × ``bin_theta``, as amcl's k-d tree
    leaves); occupied bins that touch (26-neighbourhood, heading periodic) form a cluster; the
    estimate is the weighted mean and covariance of the particles of the cluster with the most
    mass. Unlike the global weighted mean, it stays on one hypothesis of a multi-modal belief
    (two twin rooms, a half-turned pose) instead of landing between them. For a unimodal belief
    it equals the weighted mean.
    """
    w = weights / weights.sum()
    n_theta = _theta_bins(bin_theta)
    ix, iy, it = _bin_indices(poses, bin_xy, bin_theta)
    ix = ix - ix.min()
    iy = iy - iy.min()
    shape = (int(ix.max()) + 1, int(iy.max()) + 1, n_theta)
    occupied = np.zeros(shape, dtype=np.bool_)
    occupied[ix, iy, it] = True
    labels, count = _label_bins(occupied)
    particle_label = labels[ix, iy, it]
    mass = np.bincount(particle_label, weights=w, minlength=count)
    best = int(np.argmax(mass))
    members = particle_label == best
    sub_poses, sub_w = poses[members], w[members]
    mean = weighted_mean(sub_poses, sub_w)
    return ClusterEstimate(mean, weighted_covariance(sub_poses, sub_w, mean), float(mass[best]), int(count))


@numba.njit(cache=True)
def _belief_summary_batch(poses, w, offsets, bin_xy, n_theta, means, covs, sums):  # pragma: no cover - compiled
    """:func:`_belief_summary` of many beliefs in one call: belief ``e`` is the rows
    ``offsets[e]:offsets[e + 1]`` of ``poses`` and ``w``; its mean, covariance and the two sums
    go to ``means[e]``, ``covs[e]`` and ``sums[e]``."""
    for e in range(offsets.shape[0] - 1):
        a = offsets[e]
        b = offsets[e + 1]
        neg_p_log_p, squares = _belief_summary(poses[a:b], w[a:b], bin_xy, n_theta, means[e], covs[e])
        sums[e, 0] = neg_p_log_p
        sums[e, 1] = squares


def belief_summaries(
    poses: list[NDArray[np.float64]],
    weights: list[NDArray[np.float64]],
    bin_xy: float = 0.25,
    bin_theta: float = math.radians(15.0),
) -> list[BeliefSummary]:
    """:func:`belief_summary` of many beliefs, the ordinary ones (finite poses, at least one
    particle) in one compiled call: the same numbers, belief by belief."""
    out: list[BeliefSummary | None] = [None] * len(poses)
    batch = []
    for e, (p, w) in enumerate(zip(poses, weights, strict=True)):
        if p.shape[0] == 0 or not np.isfinite(p).all():
            out[e] = belief_summary(p, w, bin_xy, bin_theta)
        else:
            batch.append(e)
    if batch:
        offsets = np.zeros(len(batch) + 1, dtype=np.int64)
        for k, e in enumerate(batch):
            offsets[k + 1] = offsets[k] + poses[e].shape[0]
        stacked = np.concatenate([poses[e] for e in batch])
        w = np.concatenate([weights[e] / weights[e].sum() for e in batch])
        n_theta = _theta_bins(bin_theta)
        means = np.empty((len(batch), 3))
        covs = np.empty((len(batch), 3, 3))
        sums = np.empty((len(batch), 2))
        _belief_summary_batch(np.ascontiguousarray(stacked, dtype=np.float64), w, offsets, float(bin_xy), n_theta,
                              means, covs, sums)
        log_volume = math.log(bin_xy * bin_xy * (2.0 * math.pi / n_theta))
        for k, e in enumerate(batch):
            out[e] = BeliefSummary(means[k], covs[k], float(sums[k, 0] + log_volume), float(1.0 / sums[k, 1]))
    return out  # type: ignore[return-value]
