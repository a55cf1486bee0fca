"""Low-variance resampling (property tests), KLD-sampling's adaptive size, augmented MCL, adaptive tempering."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcl_fixtures import box_grid

from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.resampling import augmented_mcl, kld_bound, kld_sampling, low_variance_sampler
from filters.messages import LaserScan

weights_strategy = st.lists(st.floats(min_value=0.0, max_value=1e3, allow_nan=False), min_size=1, max_size=60).filter(
    lambda w: sum(w) > 1e-9
)


@settings(max_examples=200, deadline=None)
@given(weights=weights_strategy, n=st.integers(min_value=1, max_value=500), seed=st.integers(0, 2**32 - 1))
def test_low_variance_counts_are_floor_or_ceil_of_expected(weights, n, seed):
    w = np.asarray(weights)
    w = w / w.sum()
    idx = low_variance_sampler(w, np.random.default_rng(seed), n)
    counts = np.bincount(idx, minlength=w.size)
    expected = n * w
    assert counts.sum() == n
    assert np.all(counts >= np.floor(expected - 1e-9)) and np.all(counts <= np.ceil(expected + 1e-9))
    assert np.all(counts[w == 0] == 0)


def test_low_variance_is_unbiased_on_average():
    w = np.array([0.05, 0.15, 0.3, 0.5])
    rng = np.random.default_rng(0)
    mean_counts = np.mean([np.bincount(low_variance_sampler(w, rng, 7), minlength=4) for _ in range(20_000)], axis=0)
    assert np.allclose(mean_counts, 7 * w, atol=0.02)


def test_kld_bound_grows_with_bins():
    n = kld_bound(np.array([1, 2, 10, 100, 1000]), 0.05, 0.01)
    assert n[0] == 0 and np.all(np.diff(n) > 0)
    a = 2 / (9 * 99)  # Fox 2003 (Wilson–Hilferty) by hand for k = 100, z_0.99 = 2.3263
    assert n[3] == pytest.approx(99 / 0.1 * (1 - a + math.sqrt(a) * 2.3263) ** 3, rel=1e-4)


def test_kld_sampling_size_grows_with_spread_and_shrinks_when_concentrated():
    grid = box_grid()
    rng = np.random.default_rng(0)
    spread = grid.sample_free_poses(rng, 5000)
    tight = np.column_stack([rng.normal(2, 0.05, 5000), rng.normal(2, 0.05, 5000), rng.normal(0, 0.02, 5000)])
    w = np.full(5000, 1 / 5000)
    sizes = {}
    for name, poses in (("spread", spread), ("tight", tight)):
        sizes[name] = kld_sampling(poses, w, rng, 50, 20_000).size
    assert sizes["spread"] > 10 * sizes["tight"]
    assert sizes["tight"] <= kld_bound(8, 0.05, 0.01) + 1  # 2 × 2 × 2 bins at most (centred on bin edges)
    assert sizes["spread"] > 5000


def test_kld_sampling_in_the_filter_adapts_n():
    grid = box_grid()
    mcl = CoopMCL(grid, MCLConfig(kld_sampling=True, kld_min_particles=100, kld_max_particles=8000))
    mcl.reset_global(np.random.default_rng(1))
    assert mcl.n_particles == 8000
    mcl.reset_tracking([2, 2, 0], [0.01**2, 0.01**2, 0.01**2], np.random.default_rng(1))
    mcl._resample(mcl.weights, 0.0)
    assert 100 <= mcl.n_particles < 300


def test_augmented_mcl_averages_in_log_space():
    slow, fast, p = augmented_mcl(-math.inf, -math.inf, -200.0, 0.001, 0.1)
    assert slow == fast == -200.0 and p == 0.0
    for _ in range(20):
        slow, fast, p = augmented_mcl(slow, fast, -205.0, 0.001, 0.1)  # likelihood dropped by e^-5
    assert fast < slow and 0.8 < p < 1.0


def _scan(grid, pose, n=181, max_range=8.0):
    from filters.raycast import cast_rays

    angles = np.linspace(-math.pi / 2, math.pi / 2, n)
    r = cast_rays(grid.blocked, grid.resolution, grid.origin, pose[0], pose[1], pose[2] + angles, max_range)
    return LaserScan(0.0, -math.pi / 2, math.pi / (n - 1), max_range, r)


@pytest.mark.parametrize("proposal", ["uniform", "scan"])
def test_recovery_injects_particles_after_a_likelihood_collapse(proposal):
    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0), (4.0, 2.5, 4.4, 3.5), (1.0, 3.0, 1.3, 3.5)])
    here, kidnapped = np.array([1.0, 1.0, 0.3]), np.array([5.0, 3.0, -2.5])
    config = MCLConfig(n_particles=1000, update_min_distance=0.0, update_min_angle=0.0, recovery_proposal=proposal)
    mcl = CoopMCL(grid, config)
    mcl.reset_tracking(here, [0.05**2, 0.05**2, 0.02**2], np.random.default_rng(2))
    before = sum(mcl.update_laser(_scan(grid, here)).injected for _ in range(30))
    after = [mcl.update_laser(_scan(grid, kidnapped)) for _ in range(40)]
    assert sum(r.injected for r in after) > 20 * max(before, 1)
    assert after[0].log_likelihood < -10
    # ... and the injected particles let the belief find the kidnapped pose
    assert np.hypot(*(mcl.estimate().mean[:2] - kidnapped[:2])) < 0.3


def test_no_recovery_when_disabled():
    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0)])
    mcl = CoopMCL(grid, MCLConfig(n_particles=500, recovery=False))
    mcl.reset_tracking([1.0, 1.0, 0.3], [0.05**2, 0.05**2, 0.02**2], np.random.default_rng(2))
    results = [mcl.update_laser(_scan(grid, np.array([5.0, 3.0, -2.5]))) for _ in range(10)]
    assert sum(r.injected for r in results if not r.recovered) == 0


def test_scan_proposal_recovery_finds_the_kidnapped_pose():
    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0), (4.0, 2.5, 4.4, 3.5), (1.0, 3.0, 1.3, 3.5)])
    here, kidnapped = np.array([1.0, 1.0, 0.3]), np.array([5.0, 3.0, -2.5])
    # the same scan over and over from a robot that does not move: every scan is used here
    static = {"update_min_distance": 0.0, "update_min_angle": 0.0}
    mcl = CoopMCL(grid, MCLConfig(n_particles=1000, recovery_proposal="scan", **static))
    mcl.reset_tracking(here, [0.05**2, 0.05**2, 0.02**2], np.random.default_rng(2))
    for _ in range(30):
        mcl.update_laser(_scan(grid, here))
    after = [mcl.update_laser(_scan(grid, kidnapped)) for _ in range(40)]
    assert sum(r.injected for r in after) > 100
    assert np.hypot(*(mcl.estimate("cluster").mean[:2] - kidnapped[:2])) < 0.3


def _noisy(scan, rng, share=0.3):
    """The scan with ``share`` of its beams replaced by uniform random readings."""
    ranges = np.array(scan.ranges)
    bad = rng.random(ranges.size) < share
    ranges[bad] = rng.uniform(0.0, scan.range_max, int(bad.sum()))
    return LaserScan(scan.stamp, scan.angle_min, scan.angle_increment, scan.range_max, ranges)


@pytest.mark.parametrize(("proposal", "injects"), [("uniform", True), ("scan", False)])
def test_scan_recovery_does_not_inject_when_no_pose_explains_the_scan_better(proposal, injects):
    # The robot stays put; its scans turn noisy. The likelihood drops (w_fast < w_slow), but the
    # belief still explains them as well as any pose on the map: the uniform proposal injects
    # anyway (harmlessly, far from the truth), the scan proposal's search finds nothing better.
    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0), (4.0, 2.5, 4.4, 3.5), (1.0, 3.0, 1.3, 3.5)])
    here = np.array([1.0, 1.0, 0.3])
    config = MCLConfig(n_particles=1000, recovery_proposal=proposal, foreground_max_width=0.0)
    mcl = CoopMCL(grid, config)
    mcl.reset_tracking(here, [0.05**2, 0.05**2, 0.02**2], np.random.default_rng(2))
    clean = _scan(grid, here)
    for _ in range(30):
        mcl.update_laser(clean)
    rng = np.random.default_rng(3)
    after = [mcl.update_laser(_noisy(clean, rng)) for _ in range(30)]
    assert mcl._log_w_fast < mcl._log_w_slow  # recovery was asked for
    assert (sum(r.injected for r in after) > 0) == injects
    assert np.hypot(*(mcl.estimate("cluster").mean[:2] - here[:2])) < 0.1


def test_scan_recovery_search_keeps_its_pool_between_scans_and_drops_it_when_idle():
    from filters.mcl.filter import POOL_IDLE_UPDATES

    grid = box_grid(obstacles=[(2.0, 1.0, 2.5, 2.0), (4.0, 2.5, 4.4, 3.5), (1.0, 3.0, 1.3, 3.5)])
    here, kidnapped = np.array([1.0, 1.0, 0.3]), np.array([5.0, 3.0, -2.5])
    mcl = CoopMCL(grid, MCLConfig(n_particles=800, recovery_pool=64, recovery_candidates=500))
    mcl.reset_tracking(here, [0.05**2, 0.05**2, 0.02**2], np.random.default_rng(2))
    for _ in range(20):
        mcl.update_laser(_scan(grid, here))
    assert mcl._pool.shape == (0, 3)  # no recovery, no search
    for _ in range(20):
        mcl.update_laser(_scan(grid, kidnapped))
    assert mcl._pool.shape == (64, 3)
    # the pool holds the kidnapped pose, climbed to within a few centimetres
    best = np.hypot(*(mcl._pool[:, :2] - kidnapped[:2]).T).min()
    assert best < 0.1
    for _ in range(POOL_IDLE_UPDATES + 60):
        mcl.update_laser(_scan(grid, kidnapped))
    assert mcl._pool.shape == (0, 3)


def _ess(log_weights):
    w = np.exp(log_weights - log_weights.max())
    return w.sum() ** 2 / np.dot(w, w)


@pytest.mark.parametrize("n, prior_sd, target_fraction", [(400, 0.0, 0.5), (400, 0.5, 0.1), (20_000, 2.0, 0.02)])
def test_adaptive_tempering_finds_the_largest_scale_that_keeps_the_target_ess(n, prior_sd, target_fraction):
    from filters.mcl.particles import adaptive_tempering

    rng = np.random.default_rng(11)
    prior = rng.normal(0.0, prior_sd, n)
    loglik = rng.normal(0.0, 60.0, n)
    target = target_fraction * n
    scale = adaptive_tempering(prior, loglik, target)
    low, high = 0.0, 1.0  # reference: bisection to the last bit
    for _ in range(80):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if _ess(prior + mid * loglik) >= target else (low, mid)
    assert 0.0 < scale < 1.0
    assert _ess(prior + scale * loglik) >= target * (1 - 1e-12)  # from the feasible side
    assert scale == pytest.approx(low, abs=1e-8)


def test_adaptive_tempering_ends_of_the_range():
    from filters.mcl.particles import adaptive_tempering

    rng = np.random.default_rng(12)
    flat = np.zeros(400)
    gentle = rng.normal(0.0, 0.01, 400)
    assert adaptive_tempering(flat, gentle, 200.0) == 1.0  # the full likelihood keeps N_eff
    degenerate = np.full(400, -1e3)
    degenerate[0] = 0.0  # one particle holds the belief: no scale reaches 200
    assert adaptive_tempering(degenerate, rng.normal(0.0, 50.0, 400), 200.0) == 0.0
    assert adaptive_tempering(flat, rng.normal(0.0, 50.0, 400), 0.0) == 1.0  # disabled
    with_nan = rng.normal(0.0, 50.0, 400)
    with_nan[:5] = np.nan  # non-finite entries take no part
    scale = adaptive_tempering(flat, with_nan, 100.0)
    assert _ess(scale * with_nan[5:]) >= 100.0 * (1 - 1e-12)
