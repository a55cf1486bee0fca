"""Readers of recorded robot logs, turned into the filter's sensor messages.

:mod:`.carmen` reads CARMEN logs (``FLASER`` scans, ``ODOM`` wheel odometry), e.g. the Intel
Research Lab log. The corrected poses such logs carry are ground truth: kept apart from the
messages, for scoring and for building a map with known poses, never for the filter's updates.
"""

from filters.logs.carmen import (
    CarmenLogError,
    CarmenReader,
    FLaserRecord,
    OdomRecord,
    ReaderStats,
    ScanStep,
    chain_increments,
    laser_scan,
    odometry_increments,
    scan_steps,
)

__all__ = [
    "CarmenLogError",
    "CarmenReader",
    "FLaserRecord",
    "OdomRecord",
    "ReaderStats",
    "ScanStep",
    "chain_increments",
    "laser_scan",
    "odometry_increments",
    "scan_steps",
]
