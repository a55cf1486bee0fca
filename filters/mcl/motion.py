"""The odometry motion model, Probabilistic Robotics Table 5.6 (variance form), vectorised.

The odometry increment ū = (x̄_{t−1}, x̄_t) is decomposed into a first rotation, a translation and
a second rotation; each is perturbed by zero-mean Gaussian noise whose *variance* grows with the
motion:

    δ̂rot1  = δrot1  − ε(α1·δrot1² + α2·δtrans²)
    δ̂trans = δtrans − ε(α3·δtrans² + α4·(δrot1² + δrot2²))
    δ̂rot2  = δrot2  − ε(α1·δrot2² + α2·δtrans²)

where ε(b²) is a sample of N(0, b²). Two cases need care, and are handled in
:func:`decompose_odometry`:

* **Pure rotation.** When the translation is below :data:`PURE_ROTATION_MAX_TRANSLATION`, its
  direction is wheel-slip noise, not a motion; using it as δrot1 would inject up to π/2 of
  heading noise (α1·δrot1²) into a robot that turned in place. So δrot1 = 0 and the whole turn is
  δrot2; the tiny translation is applied along the heading.
* **Backwards motion.** Driving backwards gives δrot1 ≈ ±π, and the noise α1·δrot1² would be
  enormous. Instead the translation is made negative and both rotations are taken modulo π
  (δrot1 − π, δrot2 − π): the same mean motion, with noise that scales with how much the robot
  actually turned.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.geometry import wrap_angle

PURE_ROTATION_MAX_TRANSLATION = 0.01
"""Translations (m) below this are treated as noise of a turn in place (see module docstring)."""


def decompose_odometry(pose_before: ArrayLike, pose_after: ArrayLike) -> tuple[float, float, float]:
    """(δrot1, δtrans, δrot2) of an odometry increment, with δtrans < 0 for backward motion."""
    a = np.asarray(pose_before, dtype=np.float64)
    b = np.asarray(pose_after, dtype=np.float64)
    dx, dy = float(b[0] - a[0]), float(b[1] - a[1])
    trans = math.hypot(dx, dy)
    turn = float(wrap_angle(b[2] - a[2]))
    if trans < PURE_ROTATION_MAX_TRANSLATION:
        # Along the heading: project the (tiny) displacement onto it, so the sign is kept.
        along = dx * math.cos(a[2]) + dy * math.sin(a[2])
        return 0.0, along, turn
    rot1 = float(wrap_angle(math.atan2(dy, dx) - a[2]))
    if abs(rot1) > math.pi / 2.0:
        rot1 = float(wrap_angle(rot1 - math.pi))
        trans = -trans
    rot2 = float(wrap_angle(turn - rot1))
    return rot1, trans, rot2


def motion_noise_variances(
    rot1: float, trans: float, rot2: float, alphas: tuple[float, float, float, float]
) -> tuple[float, float, float]:
    """The variances of the three noise terms of Table 5.6 for one increment."""
    a1, a2, a3, a4 = alphas
    var_rot1 = a1 * rot1 * rot1 + a2 * trans * trans
    var_trans = a3 * trans * trans + a4 * (rot1 * rot1 + rot2 * rot2)
    var_rot2 = a1 * rot2 * rot2 + a2 * trans * trans
    return var_rot1, var_trans, var_rot2


def motion_parameters(
    odom_before: ArrayLike, odom_after: ArrayLike, alphas: tuple[float, float, float, float]
) -> tuple[float, float, float, float, float, float]:
    """(δrot1, δtrans, δrot2) of an odometry increment and the standard deviations of their
    noise: the six numbers :func:`move_particles` moves every particle by."""
    rot1, trans, rot2 = decompose_odometry(odom_before, odom_after)
    var_rot1, var_trans, var_rot2 = motion_noise_variances(rot1, trans, rot2, alphas)
    return rot1, trans, rot2, math.sqrt(var_rot1), math.sqrt(var_trans), math.sqrt(var_rot2)


def move_particles(
    poses: NDArray[np.float64],
    motion: tuple[float, float, float, float, float, float],
    noise: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The particles ``poses`` (N, 3) moved by ``motion`` (:func:`motion_parameters`) with the
    (N, 3) standard normal ``noise`` drawn for them; a new array."""
    moved = np.empty((poses.shape[0], 3))
    _move(np.ascontiguousarray(poses, dtype=np.float64), *motion, noise, moved)
    return moved


def sample_motion_model_odometry(
    poses: NDArray[np.float64],
    odom_before: ArrayLike,
    odom_after: ArrayLike,
    alphas: tuple[float, float, float, float],
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """Move every particle by the odometry increment, each with its own noise sample.

    ``poses`` (N, 3) is not modified; the moved poses are returned (heading wrapped).
    """
    motion = motion_parameters(odom_before, odom_after, alphas)
    noise = rng.standard_normal((poses.shape[0], 3))
    return move_particles(poses, motion, noise)


@numba.njit(cache=True)
def _move(poses, rot1, trans, rot2, sd_rot1, sd_trans, sd_rot2, noise, out):
    """The body of :func:`sample_motion_model_odometry`, one pass over the particles (the
    noise is drawn beforehand from the filter's Generator)."""
    two_pi = 2.0 * math.pi
    for i in range(poses.shape[0]):
        heading = poses[i, 2] + (rot1 - sd_rot1 * noise[i, 0])
        trans_hat = trans - sd_trans * noise[i, 1]
        out[i, 0] = poses[i, 0] + trans_hat * math.cos(heading)
        out[i, 1] = poses[i, 1] + trans_hat * math.sin(heading)
        theta = heading + (rot2 - sd_rot2 * noise[i, 2])
        out[i, 2] = math.pi - ((math.pi - theta) % two_pi)  # wrap to (-π, π], as geometry.wrap_angle


@numba.njit(cache=True)
def move_particles_batch(poses, offsets, motions, noise, out):  # pragma: no cover - compiled
    """:func:`move_particles` of many particle sets in one call: set ``e`` is the rows
    ``offsets[e]:offsets[e + 1]`` of ``poses``, ``noise`` and ``out``, moved by the six
    numbers ``motions[e]`` (the same per-particle operations as the single call)."""
    for e in range(offsets.shape[0] - 1):
        a = offsets[e]
        b = offsets[e + 1]
        m = motions[e]
        _move(poses[a:b], m[0], m[1], m[2], m[3], m[4], m[5], noise[a:b], out[a:b])
