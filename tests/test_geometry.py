"""Planar pose helpers of filters.geometry not covered with the odometry and the filter."""

import math

import numpy as np

from filters.geometry import pose_errors


def test_pose_errors_are_the_distance_and_the_wrapped_absolute_heading_difference() -> None:
    poses = np.array([[1.0, 2.0, 3.1], [0.0, 0.0, -0.5]])
    reference = np.array([[4.0, 6.0, -3.1], [0.0, 0.0, 0.5]])
    position, heading = pose_errors(poses, reference)
    np.testing.assert_allclose(position, [5.0, 0.0])
    np.testing.assert_allclose(heading, [2.0 * math.pi - 6.2, 1.0])
