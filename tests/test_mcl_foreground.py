"""Foreground blobs (likely people) in a scan, and why the filter drops their beams."""

import math

import numpy as np
import pytest

from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.foreground import foreground_blobs

N = 181
INC = math.pi / (N - 1)


def _flags(ranges, max_width=0.45, min_jump=0.3, range_max=8.0):
    return np.flatnonzero(foreground_blobs(np.asarray(ranges, dtype=float), INC, range_max, max_width, min_jump))


def test_a_person_in_front_of_a_wall_is_flagged_and_nothing_else():
    r = np.full(N, 4.0)
    r[80:91] = 1.0  # chord 2·sin(5°) ≈ 0.17 m
    assert _flags(r).tolist() == list(range(80, 91))
    assert _flags(r, max_width=0.0).size == 0


def test_walls_and_wide_objects_are_not_blobs():
    wide = np.full(N, 4.0)
    wide[40:121] = 1.0  # 80° at 1 m: a 1.3 m wide box, not a person
    assert _flags(wide).size == 0
    step = np.full(N, 4.0)
    step[:90] = 1.0  # a wall that continues to the end of the scan: one side only
    assert _flags(step).size == 0
    ramp = np.linspace(1.0, 3.0, N)  # a wall seen obliquely, no jump at all
    assert _flags(ramp).size == 0
    hole = np.full(N, 1.0)
    hole[50:56] = 8.0  # a doorway: farther than both sides
    assert _flags(hole).size == 0


def test_blobs_at_the_end_of_the_scan_or_within_the_jump_are_kept():
    r = np.full(N, 4.0)
    r[:5] = 1.0  # the scan ends on it: what lies beyond is not seen
    assert _flags(r).size == 0
    r = np.full(N, 4.0)
    r[90:95] = 3.8  # closer than the wall by less than the jump: part of the wall
    assert _flags(r).size == 0


def test_a_blob_against_no_returns_is_flagged_and_no_returns_never_are():
    r = np.full(N, 8.0)  # open space: nothing within range
    r[100:104] = 2.0
    assert _flags(r).tolist() == [100, 101, 102, 103]
    assert _flags(np.full(N, 8.0)).size == 0


@pytest.fixture(scope="module")
def office():
    from coopmcl_env.world.localization_runs import office_world

    return office_world(people=False).grid


def test_walker_in_a_doorway_no_longer_favours_the_half_turned_twin(office):
    """The kidnapping test's failure (seed 15): the robot waits in room S4's door while the
    corridor walker stands half a metre ahead, hiding 40° of the scan. With those beams weighed
    as short readings, the true pose and its half-turned twin (room N1's door, the office's
    symmetry) score alike and the twin often wins; without them the truth wins clearly."""
    from coopmcl_env.world.laser import LaserConfig, LaserSimulator

    laser = LaserSimulator(office, LaserConfig())
    truth = np.array([15.85, 5.0, 1.26])
    twin = np.array([16.9 - truth[0], 12.0 - truth[1], truth[2] - math.pi])
    walker_xy, walker_r = np.array([[16.22, 5.4]]), np.array([0.2])
    exact = LaserSimulator(office, LaserConfig(sigma_hit=0.0, p_short=0.0, p_max=0.0, p_rand=0.0))
    on_walker = np.flatnonzero(
        exact.scan(truth, 0.0, np.random.default_rng(0), walker_xy, walker_r).ranges
        < exact.scan(truth, 0.0, np.random.default_rng(0)).ranges - 0.05
    )
    margins = {}
    for width in (0.0, 0.45):
        mcl = CoopMCL(office, MCLConfig(n_particles=10, foreground_max_width=width))
        gaps = []
        for seed in range(5):
            scan = laser.scan(truth, 0.0, np.random.default_rng(seed), walker_xy, walker_r)
            if width:
                flagged = foreground_blobs(np.minimum(scan.ranges, 8.0), scan.angle_increment, 8.0, width, 0.3)
                assert flagged[on_walker].mean() > 0.95  # a noisy reading at its edge may fall outside
            ranges, range_max = mcl._check_scan(scan)
            z, angles = mcl._beams_used(scan, ranges, range_max)
            truth_ll, twin_ll = mcl._scan_log_likelihood(np.array([truth, twin]), z, angles, range_max)
            gaps.append(truth_ll - twin_ll)
        margins[width] = float(np.mean(gaps))
    assert on_walker.size > 30
    assert margins[0.0] < 1.0 and margins[0.45] > 2.0
