"""Camera calibration from the robot's side: Tsai's coplanar method and its data file."""

from filters.calibration.points_file import PointsData, PointsFileError, read_points, write_points
from filters.calibration.tsai import (
    MIN_POINTS_COPLANAR,
    MIN_POINTS_FULL,
    CalibrationInputError,
    CameraConstants,
    CameraConstantsLike,
    TsaiCalibration,
    calibrate_coplanar,
    reprojection_errors,
)

__all__ = [
    "MIN_POINTS_COPLANAR",
    "MIN_POINTS_FULL",
    "CalibrationInputError",
    "CameraConstants",
    "CameraConstantsLike",
    "PointsData",
    "PointsFileError",
    "TsaiCalibration",
    "calibrate_coplanar",
    "read_points",
    "reprojection_errors",
    "write_points",
]
