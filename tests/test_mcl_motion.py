"""sample_motion_model_odometry: analytic mean and variance, pure rotation, backwards motion."""

import math

import numpy as np
import pytest

from filters.geometry import wrap_angle
from filters.mcl.motion import decompose_odometry, motion_noise_variances, sample_motion_model_odometry

ALPHAS = (0.05, 0.02, 0.04, 0.01)
N = 200_000


def _recover(start, moved, nominal_rot1):
    """(δ̂rot1, δ̂trans, δ̂rot2) of each sample, from start (3,) to moved (N, 3); δ̂trans is signed
    (a sample whose noisy translation went negative moved against the nominal direction)."""
    dx, dy = moved[:, 0] - start[0], moved[:, 1] - start[1]
    trans = np.hypot(dx, dy)
    rot1 = wrap_angle(np.arctan2(dy, dx) - start[2])
    flipped = np.abs(wrap_angle(rot1 - nominal_rot1)) > math.pi / 2
    trans = np.where(flipped, -trans, trans)
    rot1 = np.where(flipped, wrap_angle(rot1 - math.pi), rot1)
    rot2 = wrap_angle(moved[:, 2] - start[2] - rot1)
    return rot1, trans, rot2


@pytest.mark.parametrize("motion", [(0.3, 0.5, -0.2), (-0.1, 0.2, 0.4), (0.0, 1.0, 0.0)])
def test_samples_have_the_analytic_mean_and_variance(motion):
    rot1, trans, rot2 = motion
    start = np.array([1.0, 2.0, 0.7])
    after = np.array([start[0] + trans * math.cos(start[2] + rot1), start[1] + trans * math.sin(start[2] + rot1),
                      start[2] + rot1 + rot2])
    assert np.allclose(decompose_odometry(start, after), motion, atol=1e-12)
    rng = np.random.default_rng(1)
    moved = sample_motion_model_odometry(np.tile(start, (N, 1)), start, after, ALPHAS, rng)
    r1, t, r2 = _recover(start, moved, rot1)
    v1, vt, v2 = motion_noise_variances(rot1, trans, rot2, ALPHAS)
    for sample, mean, var in ((r1, rot1, v1), (t, trans, vt), (r2, rot2, v2)):
        se = math.sqrt(var / N)
        assert abs(sample.mean() - mean) < 5 * se + 1e-12
        assert sample.var() == pytest.approx(var, rel=0.03, abs=1e-12)
    # Position: E[x'] = x + δtrans·cos(θ + δrot1)·exp(−σ²_rot1 / 2) (noise terms independent).
    expected_x = start[0] + trans * math.cos(start[2] + rot1) * math.exp(-v1 / 2)
    expected_y = start[1] + trans * math.sin(start[2] + rot1) * math.exp(-v1 / 2)
    assert moved[:, 0].mean() == pytest.approx(expected_x, abs=5 * math.sqrt((vt + trans**2 * v1) / N))
    assert moved[:, 1].mean() == pytest.approx(expected_y, abs=5 * math.sqrt((vt + trans**2 * v1) / N))


def test_pure_rotation_adds_no_rot1_noise():
    start = np.array([0.0, 0.0, 0.0])
    after = np.array([0.001, 0.0005, 1.0])  # a turn in place with 1 mm of wheel slip
    rot1, trans, rot2 = decompose_odometry(start, after)
    assert rot1 == 0.0 and rot2 == pytest.approx(1.0) and abs(trans) <= 0.0012
    moved = sample_motion_model_odometry(np.tile(start, (N, 1)), start, after, ALPHAS, np.random.default_rng(2))
    # heading variance = α1·rot2² (+ α2·trans², negligible): no α1·rot1² term from atan2 of noise
    assert moved[:, 2].var() == pytest.approx(ALPHAS[0] * 1.0, rel=0.03)
    assert np.hypot(moved[:, 0], moved[:, 1]).mean() < 0.15


def test_backwards_motion_is_a_negative_translation_with_small_noise():
    start = np.array([0.0, 0.0, 0.0])
    after = np.array([-0.5, 0.0, 0.0])
    rot1, trans, rot2 = decompose_odometry(start, after)
    assert (rot1, trans, rot2) == pytest.approx((0.0, -0.5, 0.0), abs=1e-12)
    moved = sample_motion_model_odometry(np.tile(start, (N, 1)), start, after, ALPHAS, np.random.default_rng(3))
    assert moved[:, 0].mean() == pytest.approx(-0.5, abs=0.01)
    # heading noise only from α2·trans² (not α1·π²)
    assert moved[:, 2].var() == pytest.approx(2 * ALPHAS[1] * 0.25, rel=0.03)


def test_zero_noise_is_exact_composition():
    start = np.array([[1.0, 1.0, 0.3], [2.0, -1.0, -2.0]])
    moved = sample_motion_model_odometry(start, [0, 0, 0], [0.2, 0.1, 0.5], (0, 0, 0, 0), np.random.default_rng(0))
    from filters.geometry import compose

    assert np.allclose(moved, compose(start, [0.2, 0.1, 0.5]))
