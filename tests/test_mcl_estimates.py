"""Estimates: circular mean, covariance, N_eff, the paper's error, entropy, raster."""

import itertools
import math

import numpy as np
import pytest

from filters.mcl.estimates import (
    belief_entropy,
    belief_raster,
    effective_sample_size,
    sample_error,
    weighted_covariance,
    weighted_mean,
)


def test_circular_mean_across_the_wrap():
    poses = np.array([[0, 0, math.pi - 0.1], [2, 0, -math.pi + 0.1]])
    m = weighted_mean(poses, np.array([0.5, 0.5]))
    assert m[:2] == pytest.approx([1, 0]) and abs(abs(m[2]) - math.pi) < 1e-9
    cov = weighted_covariance(poses, np.array([0.5, 0.5]))
    assert cov[2, 2] == pytest.approx(0.01)


def test_ess_and_sample_error():
    assert effective_sample_size(np.full(10, 0.1)) == pytest.approx(10)
    assert effective_sample_size(np.array([1.0, 0, 0])) == pytest.approx(1)
    poses = np.array([[0.0, 0, 0], [3.0, 4.0, 0]])
    assert sample_error(poses, np.array([0.5, 0.5]), [0, 0]) == pytest.approx(2.5)


def test_entropy_of_a_uniform_belief_matches_the_analytic_value():
    rng = np.random.default_rng(0)
    n, (w, h) = 400_000, (4.0, 2.5)
    poses = np.column_stack([rng.uniform(0, w, n), rng.uniform(0, h, n), rng.uniform(-math.pi, math.pi, n)])
    h_est = belief_entropy(poses, np.full(n, 1 / n))
    assert h_est == pytest.approx(math.log(w * h * 2 * math.pi), abs=0.01)


def test_entropy_decreases_as_the_belief_concentrates():
    rng = np.random.default_rng(1)
    n = 20_000
    values = []
    for s in (2.0, 1.0, 0.5, 0.2, 0.05):
        # centred in a bin (3.125 m, 7.5°), so the narrowest one falls in a single bin
        poses = np.column_stack([rng.normal(3.125, s, n), rng.normal(3.125, s, n),
                                 rng.normal(math.radians(7.5), min(s, 3.0) / 5, n)])
        values.append(belief_entropy(poses, np.full(n, 1 / n)))
    assert all(a > b for a, b in itertools.pairwise(values))
    assert values[-1] == pytest.approx(math.log(0.25 * 0.25 * math.radians(15)), abs=0.3)  # ~ one bin


def test_entropy_uses_the_weights():
    poses = np.array([[0.1, 0.1, 0.0], [5.1, 5.1, 0.0]])
    assert belief_entropy(poses, np.array([1.0, 0.0])) < belief_entropy(poses, np.array([0.5, 0.5]))
    assert belief_entropy(poses, np.array([0.5, 0.5])) - belief_entropy(poses, np.array([1.0, 0.0])) == pytest.approx(
        math.log(2))


def test_belief_raster():
    poses = np.array([[0.5, 0.5, 0.0], [9.5, 4.5, math.pi - 0.01], [20, 20, 0]])
    r = belief_raster(poses, np.array([0.25, 0.5, 0.25]), (0.0, 0.0), (10.0, 5.0), (5, 10), n_headings=4)
    assert r.shape == (4, 5, 10) and r.dtype == np.float32
    assert r[2, 0, 0] == pytest.approx(0.25) and r[3, 4, 9] == pytest.approx(0.5)
    assert r.sum() == pytest.approx(0.75)
