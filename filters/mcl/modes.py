"""The belief's modes: particles grouped around the heaviest bins — the hypotheses the scripted
target-point planner tries to tell apart, and those a learned policy observes."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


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
    radius: float = 1.0,
    heading: float = math.radians(45.0),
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
