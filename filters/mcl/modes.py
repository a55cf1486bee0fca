"""The belief's modes: particles grouped around the heaviest bins — the hypotheses the scripted
target-point planner tries to tell apart, and those a learned policy observes."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from filters.geometry import mod_two_pi

#: The modes' gates: a particle joins a mode within this distance (m) and heading (rad) of its mean.
MODE_RADIUS_M = 1.0
MODE_HEADING_RAD = math.radians(45.0)


@dataclass(frozen=True)
class Hypotheses:
    """The belief's modes: (K, 3) mean poses, (K,) masses (summing to ≤ 1), (N,) the mode of
    each particle (−1: in none of the K)."""

    poses: NDArray[np.float64]
    mass: NDArray[np.float64]
    labels: NDArray[np.int64]


def hypotheses(
    particles: NDArray[np.float64],
    weights: NDArray[np.float64],
    max_modes: int = 8,
    radius: float = MODE_RADIUS_M,
    heading: float = MODE_HEADING_RAD,
    min_mass: float = 0.01,
) -> Hypotheses:
    """Greedy mode seeking: repeatedly take the heaviest ``radius``-metre × 45° bin of the
    particles not yet assigned, gather the unassigned particles within ``radius`` and
    ``heading`` of its weighted mean, and call them one hypothesis — up to ``max_modes``
    modes of at least ``min_mass``. Vectorised over particles; K iterations."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / max(float(w.sum()), 1e-300)
    xy, th = particles[:, :2], particles[:, 2]
    labels = np.full(particles.shape[0], -1, dtype=np.int64)
    n_theta = max(1, round(2 * math.pi / heading))
    bx = np.floor(xy[:, 0] / radius).astype(np.int64)
    by = np.floor(xy[:, 1] / radius).astype(np.int64)
    bt = np.floor((th + math.pi) / (2 * math.pi) * n_theta).astype(np.int64) % n_theta
    key = (bx - bx.min()) * 1_000_003 + (by - by.min()) * 97 + bt
    poses, mass = [], []
    for k in range(max_modes):
        free = labels < 0
        if not free.any():
            break
        uniq, inv = np.unique(key[free], return_inverse=True)
        bin_mass = np.bincount(inv, weights=w[free], minlength=uniq.size)
        best = uniq[int(np.argmax(bin_mass))]
        seed = free & (key == best)
        centre = _mean_pose(particles[seed], w[seed])
        near = free & (np.hypot(*(xy - centre[:2]).T) <= radius) & (np.abs(_wrap(th - centre[2])) <= heading)
        m = float(w[near].sum())
        if m < min_mass:
            break
        centre = _mean_pose(particles[near], w[near])
        labels[near] = k
        poses.append(centre)
        mass.append(m)
    if not poses:
        return Hypotheses(np.zeros((0, 3)), np.zeros(0), labels)
    return Hypotheses(np.array(poses), np.array(mass), labels)


def _wrap(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles to [-π, π). Not :func:`filters.geometry.wrap_angle`: that one rounds differently in
    the last bit, so a heading gap right at the threshold could fall on its other side and change
    the modes."""
    return np.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def _mean_pose(poses: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    s = max(float(w.sum()), 1e-300)
    x, y = (w @ poses[:, :2]) / s
    th = math.atan2(float(w @ np.sin(poses[:, 2])), float(w @ np.cos(poses[:, 2])))
    return np.array([x, y, th])


# ---------------------------------------------------------------------- compiled, with spreads
class ModeEstimates(NamedTuple):
    """The belief's modes as :func:`mode_estimates` finds them: (K, 3) mean poses, (K,) masses
    (summing to ≤ 1), (K, 2) spreads (the weighted RMS distance of the mode's particles from its
    mean in metres, the weighted RMS heading residual in radians), (N,) the mode of each
    particle (−1: in none of the K). Modes in the order they were found, as :func:`hypotheses`."""

    poses: NDArray[np.float64]
    mass: NDArray[np.float64]
    spread: NDArray[np.float64]
    labels: NDArray[np.int64]


def mode_estimates(
    particles: NDArray[np.float64],
    weights: NDArray[np.float64],
    max_modes: int = 8,
    radius: float = MODE_RADIUS_M,
    heading: float = MODE_HEADING_RAD,
    min_mass: float = 0.01,
) -> ModeEstimates:
    """:func:`hypotheses`' greedy mode seeking in one compiled call, with each mode's spread: an
    observation's per-step read-out, where the numpy version's dozen calls per mode cost more
    than the work. The same bins, the same choice of the heaviest (bin masses summed in
    particle order, as ``np.bincount`` does, ties to the lowest key); the means and masses sum
    in particle order, so they can differ from :func:`hypotheses`' in the last bits (and a
    particle right at a gate's edge may then fall on its other side). Particles with a
    non-finite pose join no mode."""
    modes, labels = _greedy_modes(
        np.ascontiguousarray(particles, dtype=np.float64),
        np.ascontiguousarray(weights, dtype=np.float64),
        float(radius),
        float(heading),
        max(1, round(2 * math.pi / heading)),
        max(int(max_modes), 0),
        float(min_mass),
    )
    return ModeEstimates(modes[:, :3], modes[:, 3], modes[:, 4:], labels)


@numba.njit(cache=True)
def _dense_bins(keys, out):  # pragma: no cover - compiled
    """Writes into ``out`` (N,) the rank of each non-negative key among the distinct ones
    (ascending; −1 for a negative key, a particle left out) and returns the number of distinct
    keys: a dense bin index whose order is the keys'. Hashing, as in ``_bin_masses`` of
    :mod:`filters.mcl.estimates`, then sorting only the distinct keys."""
    n = keys.shape[0]
    size = 16
    while size < 2 * n:
        size *= 2
    mask = size - 1
    table = np.full((size, 2), -1, dtype=np.int64)  # per slot: its key, its bin in first-seen order
    distinct = np.empty(n, dtype=np.int64)
    n_bins = 0
    for i in range(n):
        key = keys[i]
        if key < 0:
            out[i] = -1
            continue
        h = np.int64((np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(40)) & mask
        while table[h, 0] != key and table[h, 0] != -1:
            h = (h + 1) & mask
        if table[h, 0] == -1:
            table[h, 0] = key
            table[h, 1] = n_bins
            distinct[n_bins] = key
            n_bins += 1
        out[i] = table[h, 1]
    order = np.argsort(distinct[:n_bins])
    for j in range(n_bins):
        distinct[order[j]] = j  # now the rank of each first-seen bin
    for i in range(n):
        if out[i] >= 0:
            out[i] = distinct[out[i]]
    return n_bins


@numba.njit(cache=True)
def _greedy_modes(poses, weights, radius, heading, n_theta, max_modes, min_mass):  # pragma: no cover - compiled
    """The loop of :func:`hypotheses` over particles: (K, 6) modes found (at most
    ``max_modes``: x, y, θ, mass, spread in metres, spread in radians) and the (N,) labels."""
    n = poses.shape[0]
    w = weights / max(weights.sum(), 1e-300)
    labels = np.full(n, -1, dtype=np.int64)
    left_out = -2  # a non-finite particle's label until the end: never free
    trig = np.empty((n, 2))  # sin θ, cos θ, computed when a mean first needs them
    has_trig = np.zeros(n, dtype=np.bool_)
    bx_min = np.iinfo(np.int64).max
    by_min = np.iinfo(np.int64).max
    for i in range(n):
        if math.isfinite(poses[i, 0]) and math.isfinite(poses[i, 1]) and math.isfinite(poses[i, 2]):
            bx_min = min(bx_min, math.floor(poses[i, 0] / radius))
            by_min = min(by_min, math.floor(poses[i, 1] / radius))
        else:
            labels[i] = left_out
    bins = np.empty(n, dtype=np.int64)
    for i in range(n):
        if labels[i] == left_out:
            bins[i] = -1
            continue
        bx = math.floor(poses[i, 0] / radius)
        by = math.floor(poses[i, 1] / radius)
        bt = math.floor((poses[i, 2] + math.pi) / (2 * math.pi) * n_theta) % n_theta
        bins[i] = (bx - bx_min) * 1_000_003 + (by - by_min) * 97 + bt
    n_bins = _dense_bins(bins, bins)
    modes = np.zeros((max_modes, 6))
    bin_mass = np.zeros(max(n_bins, 1))
    members = np.empty(n, dtype=np.int64)
    found = 0
    for k in range(max_modes):
        bin_mass[:] = 0.0
        any_free = False
        for i in range(n):
            if labels[i] == -1:
                bin_mass[bins[i]] += w[i]
                any_free = True
        if not any_free:
            break
        best = np.argmax(bin_mass)  # the first, so the lowest key, of the heaviest bins
        s = 0.0
        sx = 0.0
        sy = 0.0
        ss = 0.0
        sc = 0.0
        for i in range(n):
            if labels[i] == -1 and bins[i] == best:
                if not has_trig[i]:
                    trig[i, 0], trig[i, 1], has_trig[i] = math.sin(poses[i, 2]), math.cos(poses[i, 2]), True
                s += w[i]
                sx += w[i] * poses[i, 0]
                sy += w[i] * poses[i, 1]
                ss += w[i] * trig[i, 0]
                sc += w[i] * trig[i, 1]
        s = max(s, 1e-300)
        cx, cy, ct = sx / s, sy / s, math.atan2(ss, sc)
        n_near = 0
        m = 0.0
        sx = 0.0
        sy = 0.0
        ss = 0.0
        sc = 0.0
        for i in range(n):
            if labels[i] != -1:
                continue
            dx = poses[i, 0] - cx
            dy = poses[i, 1] - cy
            if abs(dx) > radius or abs(dy) > radius or math.hypot(dx, dy) > radius:  # the box first: cheaper
                continue
            gap = mod_two_pi(poses[i, 2] - ct + math.pi) - math.pi
            if abs(gap) <= heading:
                members[n_near] = i
                n_near += 1
                if not has_trig[i]:
                    trig[i, 0], trig[i, 1], has_trig[i] = math.sin(poses[i, 2]), math.cos(poses[i, 2]), True
                m += w[i]
                sx += w[i] * poses[i, 0]
                sy += w[i] * poses[i, 1]
                ss += w[i] * trig[i, 0]
                sc += w[i] * trig[i, 1]
        if m < min_mass:
            break
        s = max(m, 1e-300)
        cx, cy, ct = sx / s, sy / s, math.atan2(ss, sc)
        square_xy = 0.0
        square_theta = 0.0
        for j in range(n_near):
            i = members[j]
            labels[i] = k
            gap = mod_two_pi(poses[i, 2] - ct + math.pi) - math.pi
            square_xy += w[i] * ((poses[i, 0] - cx) ** 2 + (poses[i, 1] - cy) ** 2)
            square_theta += w[i] * gap * gap
        modes[k, 0], modes[k, 1], modes[k, 2] = cx, cy, ct
        modes[k, 3] = m
        modes[k, 4] = math.sqrt(square_xy / s)
        modes[k, 5] = math.sqrt(square_theta / s)
        found += 1
    for i in range(n):
        if labels[i] == left_out:
            labels[i] = -1
    return modes[:found], labels
