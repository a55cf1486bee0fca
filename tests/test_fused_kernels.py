"""The compiled kernels that fuse hot numpy chains, each against the plain numpy
reference it replaces in the hot path, on fixed seeds: bit for bit where the kernel keeps the
reference's order of operations, to the last bits where it sums in another order (said so)."""

import math

import numpy as np
import pytest

from filters.geometry import wrap_angle
from filters.mcl.estimates import (
    belief_entropy,
    belief_raster,
    belief_raster_uint8,
    belief_summary,
    effective_sample_size,
    weighted_covariance,
    weighted_mean,
)


def _beliefs():
    """Beliefs of the shapes a run goes through: global, a few hypotheses, one tight cluster,
    degenerate weights, headings on the wrap."""
    rng = np.random.default_rng(5)
    n = 400
    spread = np.column_stack([rng.uniform(-2, 25, n), rng.uniform(-1, 12, n), rng.uniform(-math.pi, math.pi, n)])
    yield spread, np.full(n, 1.0 / n)
    yield spread, rng.exponential(1.0, n) ** 8
    centres = np.array([[3.0, 4.0, 0.5], [10.0, 2.0, -2.9], [20.0, 8.0, 3.1]])
    modes = centres[rng.integers(0, 3, n)] + rng.normal(0, [0.3, 0.3, 0.2], (n, 3))
    modes[:, 2] = wrap_angle(modes[:, 2])
    yield modes, rng.uniform(0, 1, n)
    tight = np.array([7.0, 5.0, math.pi - 0.01]) + rng.normal(0, [0.02, 0.02, 0.02], (n, 3))
    tight[:, 2] = wrap_angle(tight[:, 2])
    yield tight, rng.uniform(0, 1, n)
    one = np.zeros(n)
    one[17] = 1.0
    yield modes, one


@pytest.mark.parametrize("case", range(5))
def test_belief_summary_matches_the_numpy_estimators(case):
    poses, weights = list(_beliefs())[case]
    fused = belief_summary(poses, weights, 0.25, math.radians(15.0))
    mean = weighted_mean(poses, weights)
    # Sums in particle order instead of BLAS / pairwise order: equal to the last bits.
    np.testing.assert_allclose(fused.mean, mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(fused.cov, weighted_covariance(poses, weights, mean), rtol=1e-9, atol=1e-14)
    assert fused.entropy == pytest.approx(belief_entropy(poses, weights, 0.25, math.radians(15.0)), rel=1e-12,
                                          abs=1e-12)
    assert fused.ess == pytest.approx(effective_sample_size(weights), rel=1e-12)


def test_belief_summary_falls_back_on_non_finite_poses():
    """A NaN pose goes through the numpy estimators, and fails as they do."""
    poses, weights = next(_beliefs())
    poses = poses.copy()
    poses[3, 0] = np.nan
    with pytest.raises(ValueError), np.errstate(invalid="ignore"):
        belief_entropy(poses, weights)
    with pytest.raises(ValueError), np.errstate(invalid="ignore"):
        belief_summary(poses, weights)


@pytest.mark.parametrize("case", range(5))
@pytest.mark.parametrize("headings", [1, 4])
def test_belief_raster_uint8_is_bit_identical_to_the_numpy_chain(case, headings):
    poses, weights = list(_beliefs())[case]
    origin, size, side = (-1.5, -7.0), (25.0, 25.0), 64
    # the reference: belief_raster, then BeliefObservation's scaling as it was written in numpy
    mass = belief_raster(poses, weights, origin, size, (side, side), headings)
    expected = np.zeros((headings, side, side), dtype=np.uint8)
    peak = float(mass.max())
    if peak > 0:
        np.multiply(mass, 1.0 / peak, out=mass)
        np.sqrt(mass, out=mass)
        np.multiply(mass, 255.0, out=mass)
        np.rint(mass, out=mass)
        expected[:] = mass
    out = np.full((headings, side, side), 7, dtype=np.uint8)
    belief_raster_uint8(poses, weights, origin, size, out)
    np.testing.assert_array_equal(out, expected)


def test_belief_raster_uint8_of_a_belief_off_the_window_is_zero():
    poses, weights = next(_beliefs())
    out = np.full((4, 16, 16), 9, dtype=np.uint8)
    belief_raster_uint8(poses + np.array([100.0, 0.0, 0.0]), weights, (0.0, 0.0), (10.0, 10.0), out)
    assert not out.any()


def test_compose_each_is_bit_identical_to_compose():
    from filters.geometry import compose, compose_each

    rng = np.random.default_rng(11)
    poses = np.column_stack([rng.uniform(-20, 20, 2000), rng.uniform(-20, 20, 2000), rng.uniform(-4, 4, 2000)])
    poses[:10, 2] = [math.pi, -math.pi, 0.0, math.pi - 1e-12, -math.pi + 1e-12, 1e-300, -0.0, 3.0, -3.0, 2.5]
    for delta in ([0.03, -0.001, 0.02], [0.0, 0.0, math.pi], [-1.5, 2.0, -3.1], [0.0, 0.0, 0.0]):
        np.testing.assert_array_equal(compose_each(poses, delta), compose(poses, np.asarray(delta)))


def test_single_pose_geometry_is_bit_identical_to_the_array_path():
    """compose / relative / wrap_angle of one pose take a Python-float path; it must give the
    bits the (N, 3) numpy path gives for the same rows."""
    from filters.geometry import compose, relative

    rng = np.random.default_rng(12)
    a = np.column_stack([rng.normal(0, 10, 3000), rng.normal(0, 10, 3000), rng.uniform(-7, 7, 3000)])
    b = np.column_stack([rng.normal(0, 1, 3000), rng.normal(0, 1, 3000), rng.uniform(-7, 7, 3000)])
    a[:6, 2] = [math.pi, -math.pi, 0.0, -0.0, 2 * math.pi, 1e-300]
    many_c, many_r = compose(a, b), relative(a, b)
    one_c = np.array([compose(p, q) for p, q in zip(a, b, strict=True)])
    one_r = np.array([relative(p, q) for p, q in zip(a, b, strict=True)])
    np.testing.assert_array_equal(one_c, many_c)
    np.testing.assert_array_equal(one_r, many_r)
    angles = np.concatenate([a[:, 2] * 10, [0.0, -0.0, math.pi, -math.pi, 3 * math.pi, 1e10, -1e-320]])
    np.testing.assert_array_equal(np.array([wrap_angle(float(x)) for x in angles]), wrap_angle(angles))
    assert wrap_angle(3) == wrap_angle(np.asarray(3.0)) and isinstance(wrap_angle(1), float)
    with np.errstate(invalid="ignore"):  # a non-finite heading takes the numpy path (math.cos would raise)
        assert np.isnan(compose(np.array([0.0, 0.0, np.inf]), np.zeros(3))[2])
