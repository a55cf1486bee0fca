"""Small planar-geometry helpers shared by the robot's estimator and the simulator.

Conventions (REP 103): poses are (x, y, theta) in the map frame, x right, y up, theta
counter-clockwise from +x, angles wrapped to (-pi, pi].
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64] | float:
    """Wrap angles to (-pi, pi]; scalars stay scalars."""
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
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    out = np.empty(np.broadcast_shapes(p.shape, d.shape), dtype=np.float64)
    out[..., 0] = p[..., 0] + c * d[..., 0] - s * d[..., 1]
    out[..., 1] = p[..., 1] + s * d[..., 0] + c * d[..., 1]
    out[..., 2] = wrap_angle(p[..., 2] + d[..., 2])
    return out


def relative(pose_from: ArrayLike, pose_to: ArrayLike) -> NDArray[np.float64]:
    """The delta with ``pose_from ⊕ delta == pose_to`` (``pose_from⁻¹ ⊕ pose_to``)."""
    a = np.asarray(pose_from, dtype=np.float64)
    b = np.asarray(pose_to, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), dtype=np.float64)
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    out[..., 2] = wrap_angle(b[..., 2] - a[..., 2])
    return out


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
