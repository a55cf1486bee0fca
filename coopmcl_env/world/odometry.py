"""Wheel odometry as a real robot reports it: noisy increments, integrated into a drifting frame.

The noise is the odometry motion model of *Probabilistic Robotics* (Table 5.6), in its
*variance* form. The true motion between two poses is decomposed into (δrot1, δtrans, δrot2)
and perturbed::

    δ̂rot1  = δrot1  − ε(α1·δrot1² + α2·δtrans²)
    δ̂trans = δtrans − ε(α3·δtrans² + α4·(δrot1² + δrot2²))
    δ̂rot2  = δrot2  − ε(α1·δrot2² + α2·δtrans²)

with ε(b²) a zero-mean Gaussian of *variance* b². The noisy increment is integrated into the
odometry frame's pose, which therefore drifts away from the truth as wheel odometry does. The
robot's filter samples the very same model (``sample_motion_model_odometry``); it should use
:func:`increment_variances` / :func:`perturb` so that both sides share one definition.

**Reverse motion.** Driving backwards decomposes into δrot1 ≈ ±π, δrot2 ≈ ∓π. Squaring those
would treat a 3 cm reverse move like two half turns, so (as ROS amcl does) each rotation enters
the variances as its distance to the nearest of 0 and π, ``min(|δ|, π − |δ|)``. The option
``fold_reverse_rotations`` turns this off for the textbook formulas verbatim.

**Rate.** Because the variances are quadratic in the increment, the drift per metre depends on how
often increments are taken: n increments of length d/n add up to a variance ∝ d²/n. The defaults
are tuned for ``rate_hz = 10`` at about 0.3 m/s, where a 60 m straight drive drifts by roughly
half a metre (one standard deviation) and a full turn on the spot by about 3°.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.geometry import all_finite, odometry_to_rot_trans_rot, wrap_angle
from filters.messages import OdometryIncrement

__all__ = ["OdometryConfig", "OdometrySimulator", "increment_variances", "perturb"]


@dataclass(frozen=True)
class OdometryConfig:
    """Noise parameters α1..α4 (variance form, see the module docstring) and the report rate.

    α1: rotation noise from rotation, α2: rotation noise from translation, α3: translation noise
    from translation, α4: translation noise from rotation. All dimensionless (rad²/rad², rad²/m²,
    m²/m², m²/rad²).
    """

    alpha1: float = 0.005
    alpha2: float = 5e-5
    alpha3: float = 0.01
    alpha4: float = 0.005
    rate_hz: float = 10.0
    fold_reverse_rotations: bool = True

    def __post_init__(self) -> None:
        for name in ("alpha1", "alpha2", "alpha3", "alpha4", "rate_hz"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"odometry.{name} must be a finite number, got {value!r}")
            if name == "rate_hz" and value <= 0:
                raise ValueError(f"odometry.rate_hz must be > 0, got {value!r}")
            if value < 0:
                raise ValueError(f"odometry.{name} must be >= 0, got {value!r}")
        if not isinstance(self.fold_reverse_rotations, bool):
            raise ValueError(
                f"odometry.fold_reverse_rotations must be True or False, got {self.fold_reverse_rotations!r}"
            )

    @property
    def period_s(self) -> float:
        """Seconds between two odometry reports."""
        return 1.0 / self.rate_hz


def _rotation_magnitude(rot: NDArray[np.float64], fold: bool) -> NDArray[np.float64]:
    magnitude = np.abs(rot)
    if fold:
        magnitude = np.minimum(magnitude, np.pi - magnitude)
    return magnitude


def increment_variances(
    rot1: ArrayLike, trans: ArrayLike, rot2: ArrayLike, config: OdometryConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Variances of the noise on (δrot1, δtrans, δrot2) — the one definition both the simulator
    and the filter use. Arrays broadcast; returns three arrays of the broadcast shape."""
    r1 = np.asarray(rot1, dtype=np.float64)
    t = np.asarray(trans, dtype=np.float64)
    r2 = np.asarray(rot2, dtype=np.float64)
    r1_sq = _rotation_magnitude(r1, config.fold_reverse_rotations) ** 2
    r2_sq = _rotation_magnitude(r2, config.fold_reverse_rotations) ** 2
    t_sq = t * t
    var_rot1 = config.alpha1 * r1_sq + config.alpha2 * t_sq
    var_trans = config.alpha3 * t_sq + config.alpha4 * (r1_sq + r2_sq)
    var_rot2 = config.alpha1 * r2_sq + config.alpha2 * t_sq
    if not var_rot1.shape == var_trans.shape == var_rot2.shape:
        var_rot1, var_trans, var_rot2 = (np.array(v) for v in np.broadcast_arrays(var_rot1, var_trans, var_rot2))
    return var_rot1, var_trans, var_rot2


def perturb(
    rot1: ArrayLike, trans: ArrayLike, rot2: ArrayLike, rng: np.random.Generator, config: OdometryConfig
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Sample noisy increments (δ̂rot1, δ̂trans, δ̂rot2) for arrays of true ones (vectorised).

    One ``rng.standard_normal((3, *shape))`` draw per call, so a seed fixes the result; rotations
    come back unwrapped (add them to a heading and wrap there).
    """
    r1 = np.asarray(rot1, dtype=np.float64)
    t = np.asarray(trans, dtype=np.float64)
    r2 = np.asarray(rot2, dtype=np.float64)
    var_rot1, var_trans, var_rot2 = increment_variances(r1, t, r2, config)
    z = rng.standard_normal((3, *var_rot1.shape))
    return (
        r1 - np.sqrt(var_rot1) * z[0],
        t - np.sqrt(var_trans) * z[1],
        r2 - np.sqrt(var_rot2) * z[2],
    )


def perturb_one(
    rot1: float, trans: float, rot2: float, rng: np.random.Generator, config: OdometryConfig
) -> tuple[float, float, float]:
    """:func:`perturb` of one increment in Python floats: the same operations in the same order
    and the same draw, so bit-identical (tested), without a dozen array calls per tick."""
    m1, m2 = abs(rot1), abs(rot2)
    if config.fold_reverse_rotations:
        m1, m2 = min(m1, math.pi - m1), min(m2, math.pi - m2)
    r1_sq, r2_sq, t_sq = m1 * m1, m2 * m2, trans * trans
    var_rot1 = config.alpha1 * r1_sq + config.alpha2 * t_sq
    var_trans = config.alpha3 * t_sq + config.alpha4 * (r1_sq + r2_sq)
    var_rot2 = config.alpha1 * r2_sq + config.alpha2 * t_sq
    z0, z1, z2 = rng.standard_normal(3).tolist()
    return rot1 - math.sqrt(var_rot1) * z0, trans - math.sqrt(var_trans) * z1, rot2 - math.sqrt(var_rot2) * z2


class OdometrySimulator:
    """Turns true motion into the odometry messages a robot's wheel encoders would report.

    Call :meth:`reset` with the odometry frame's initial pose (often (0, 0, 0): the odometry
    frame starts wherever the robot was switched on), then :meth:`update` with each pair of true
    poses. The caller decides the schedule (``config.period_s``); each update reports the motion
    since the previous one.
    """

    def __init__(self, config: OdometryConfig | None = None) -> None:
        self.config = config if config is not None else OdometryConfig()
        self._pose: NDArray[np.float64] | None = None
        self._stamp = 0.0

    @property
    def pose(self) -> NDArray[np.float64]:
        """The current odometry-frame pose (a copy)."""
        if self._pose is None:
            raise RuntimeError("OdometrySimulator.reset() must be called before use")
        return self._pose.copy()

    @property
    def stamp(self) -> float:
        """Time of the last report (or of the reset)."""
        return self._stamp

    def reset(self, odom_pose0: ArrayLike, stamp: float) -> None:
        """Start the odometry frame at ``odom_pose0`` at time ``stamp``."""
        self._pose = _finite_pose(odom_pose0, "odom_pose0")
        self._pose[2] = wrap_angle(self._pose[2])
        self._stamp = _finite_stamp(stamp)

    def update(
        self, true_before: ArrayLike, true_after: ArrayLike, stamp: float, rng: np.random.Generator
    ) -> OdometryIncrement:
        """Report the true motion ``true_before → true_after`` as a noisy odometry increment.

        The increment's poses are odometry-frame poses (before/after), stamped with the previous
        report's time and ``stamp``. Reading the increment back from the poses
        (:meth:`OdometryIncrement.rot_trans_rot`) gives the sampled (δ̂rot1, δ̂trans, δ̂rot2) —
        or, when the noise made δ̂trans negative, the same motion as (δ̂rot1 + π, −δ̂trans, δ̂rot2 − π).
        """
        if self._pose is None:
            raise RuntimeError("OdometrySimulator.reset() must be called before update()")
        before = _finite_pose(true_before, "true_before")
        after = _finite_pose(true_after, "true_after")
        stamp = _finite_stamp(stamp)
        if stamp < self._stamp:
            raise ValueError(f"stamp {stamp} is earlier than the previous odometry stamp {self._stamp}")
        return self.update_checked(before, after, stamp, rng)

    def update_checked(
        self, true_before: NDArray[np.float64], true_after: NDArray[np.float64], stamp: float,
        rng: np.random.Generator,
    ) -> OdometryIncrement:
        """:meth:`update` with its arguments already checked — the simulator's tick: finite
        (3,) float64 poses, a float stamp not before the last one, after :meth:`reset`."""
        rot1, trans, rot2 = odometry_to_rot_trans_rot(true_before, true_after)
        n_rot1, n_trans, n_rot2 = perturb_one(float(rot1), float(trans), float(rot2), rng, self.config)
        x, y, theta = self._pose
        heading = theta + n_rot1
        pose_after = np.array(
            [x + n_trans * math.cos(heading), y + n_trans * math.sin(heading), wrap_angle(heading + n_rot2)]
        )
        message = OdometryIncrement(
            stamp_before=self._stamp, stamp=stamp, pose_before=self._pose.copy(), pose=pose_after.copy()
        )
        self._pose = pose_after
        self._stamp = stamp
        return message


def _finite_pose(pose: ArrayLike, name: str) -> NDArray[np.float64]:
    p = np.array(pose, dtype=np.float64)
    if p.shape != (3,) or not all_finite(p):
        raise ValueError(f"{name} must be a finite (x, y, theta), got {pose!r}")
    return p


def _finite_stamp(stamp: float) -> float:
    value = float(stamp)
    if not math.isfinite(value):
        raise ValueError(f"stamp must be finite, got {stamp!r}")
    return value
