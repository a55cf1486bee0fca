"""Small planar-geometry helpers shared by the robot's estimator and the simulator.

Conventions (REP 103): poses are (x, y, theta) in the map frame, x right, y up, theta
counter-clockwise from +x, angles wrapped to (-pi, pi].
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

_TWO_PI = 2.0 * math.pi


def all_finite(values: NDArray[np.float64]) -> bool:
    """Whether every entry of a float array is finite — for the handful of numbers (a pose, a
    pixel, a few people) that the simulator and the filter check on every tick: a Python loop
    over ``tolist()`` costs a tenth of ``np.isfinite(a).all()`` at that size."""
    if values.size > 16:
        return bool(np.isfinite(values).all())
    return all(map(math.isfinite, values.ravel().tolist()))


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap angles to (-pi, pi]; scalars stay scalars."""
    if isinstance(angle, (float, int)):
        # One number: Python's float % is numpy's np.mod, bit for bit (tested), without the
        # array round trip — the simulator and the filter wrap a few scalars every tick.
        return math.pi - ((math.pi - float(angle)) % _TWO_PI)
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    if wrapped.ndim == 0:
        return float(wrapped)
    return wrapped


def compose(pose: ArrayLike, delta: ArrayLike) -> NDArray[np.float64]:
    """Pose composition ``pose ⊕ delta``: apply ``delta`` (given in the frame of ``pose``).

    Both arguments broadcast over a leading axis: shapes (3,) or (N, 3).
    """
    p = np.asarray(pose, dtype=np.float64)
    d = np.asarray(delta, dtype=np.float64)
    if p.shape == (3,) and d.shape == (3,) and math.isfinite(p[2]):
        return _compose_one(p, d)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    out = np.empty(np.broadcast_shapes(p.shape, d.shape), dtype=np.float64)
    out[..., 0] = p[..., 0] + c * d[..., 0] - s * d[..., 1]
    out[..., 1] = p[..., 1] + s * d[..., 0] + c * d[..., 1]
    out[..., 2] = wrap_angle(p[..., 2] + d[..., 2])
    return out


@numba.njit(cache=True, inline="always")
def mod_two_pi(y: float) -> float:
    """``y % 2π`` (numpy's and Python's float modulo) in compiled code, skipping the slow
    ``fmod`` when ``y`` is already in [0, 2π), where it is the identity — so bit-identical."""
    two_pi = 2.0 * math.pi
    return y if 0.0 <= y < two_pi else y % two_pi


@numba.njit(cache=True, inline="always")
def wrap_angle_compiled(angle: float) -> float:
    """:func:`wrap_angle` of one angle inside compiled kernels, bit for bit the same."""
    return math.pi - mod_two_pi(math.pi - angle)


@numba.njit(cache=True)
def _compose_each(poses, delta, out):  # pragma: no cover - compiled
    """compose(poses, delta) row by row: the numpy expression's operations in its order, and
    the same libm cos / sin, so the result is bit-identical (tested); one call instead of ten."""
    for i in range(poses.shape[0]):
        c = math.cos(poses[i, 2])
        s = math.sin(poses[i, 2])
        out[i, 0] = poses[i, 0] + c * delta[0] - s * delta[1]
        out[i, 1] = poses[i, 1] + s * delta[0] + c * delta[1]
        out[i, 2] = wrap_angle_compiled(poses[i, 2] + delta[2])


def compose_each(poses: NDArray[np.float64], delta: ArrayLike) -> NDArray[np.float64]:
    """``compose(poses, delta)`` for a set of poses (N, 3) and one delta (3,), compiled (the
    particle filter carries every particle by one odometry delta)."""
    p = np.ascontiguousarray(poses, dtype=np.float64)
    out = np.empty_like(p)
    _compose_each(p, np.ascontiguousarray(delta, dtype=np.float64).reshape(3), out)
    return out


def relative(pose_from: ArrayLike, pose_to: ArrayLike) -> NDArray[np.float64]:
    """The delta with ``pose_from ⊕ delta == pose_to`` (``pose_from⁻¹ ⊕ pose_to``)."""
    a = np.asarray(pose_from, dtype=np.float64)
    b = np.asarray(pose_to, dtype=np.float64)
    if a.shape == (3,) and b.shape == (3,) and math.isfinite(a[2]):
        return _relative_one(a, b)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.float64)
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    out[..., 2] = wrap_angle(b[..., 2] - a[..., 2])
    return out


def pose_errors(poses: ArrayLike, reference: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(N, 3) poses against (N, 3) reference poses: per pose the position error (m) and the
    absolute wrapped heading error (rad), the two numbers a localization run is scored by."""
    p = np.asarray(poses, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    return np.hypot(*(p[:, :2] - r[:, :2]).T), np.abs(wrap_angle(p[:, 2] - r[:, 2]))


def _compose_one(p: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`compose` of two single poses (finite heading) in Python floats: the same
    operations in the same order, and math.cos / sin are numpy's (libm), so bit-identical
    (tested) at a fraction of the array calls' overhead."""
    x, y, theta = p.tolist()
    dx, dy, dtheta = d.tolist()
    c, s = math.cos(theta), math.sin(theta)
    return np.array([x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle(theta + dtheta)])


def _relative_one(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`relative` of two single poses in Python floats (bit-identical, as :func:`_compose_one`)."""
    ax, ay, atheta = a.tolist()
    bx, by, btheta = b.tolist()
    c, s = math.cos(atheta), math.sin(atheta)
    dx, dy = bx - ax, by - ay
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(btheta - atheta)])


def odometry_to_rot_trans_rot(pose_before: ArrayLike, pose_after: ArrayLike) -> tuple[float, float, float]:
    """Decompose an odometry increment into (rot1, trans, rot2) (Probabilistic Robotics, 5.4).

    A pure rotation has rot1 = 0 and rot2 = the whole turn, so that no heading is invented
    from a zero translation.
    """
    a = np.asarray(pose_before, dtype=np.float64)
    b = np.asarray(pose_after, dtype=np.float64)
    dx, dy = b[0] - a[0], b[1] - a[1]
    trans = float(np.hypot(dx, dy))
    rot1 = 0.0 if trans < 1e-09 else float(wrap_angle(np.arctan2(dy, dx) - a[2]))
    rot2 = float(wrap_angle(b[2] - a[2] - rot1))
    return rot1, trans, rot2
