"""A streaming reader of CARMEN logs, and their conversion to the filter's messages.

Line formats read (whitespace separated; http://carmen.sourceforge.net/logger_playback.html):

    FLASER n r_1 … r_n  x y θ  odom_x odom_y odom_θ  ipc_timestamp ipc_hostname logger_timestamp
    ODOM   x y θ  tv rv accel  ipc_timestamp ipc_hostname logger_timestamp

Every other message type (``PARAM``, ``NEFF``, ``RLASER``, ``ROBOTLASER1``, ``RAWLASER1``,
``TRUEPOS``, ``SYNC``, …), comments (``#``) and blank lines are skipped and counted, never an
error. A line that cannot be one of the two read types — truncated, an ``FLASER`` whose count
does not match its ranges, a non-numeric, non-finite or negative field, a stamp far before the
line before it, an odometry pose that jumps further than a robot drives between two lines — or
that starts with no message type at all (binary data) raises :class:`CarmenLogError` naming the
file and the line; with ``skip_bad=True`` it is skipped and counted instead.

**Corrected logs** (SLAM output, e.g. the Intel Research Lab log of Schaefer et al.'s PLE): the
``FLASER`` pose is the SLAM-corrected pose (ground truth for scoring and mapping), and right after
each scan an *anchor* ``ODOM`` line carrying that corrected pose re-anchors the odometry; the
``ODOM`` lines that follow are raw wheel odometry dead-reckoned from it. Anchors are stamped 0,
but late in the Intel log some carry a denormal (1e-42) or a garbage stamp (1.13 s at t = 2490 s),
so an anchor is the first ``ODOM`` after an ``FLASER`` whose stamp is below 1 µs *or* whose pose
equals the scan's pose (to 1e-6): 863 + 47 = 910 anchors there, one after every scan. The jump
from the last dead-reckoned pose *into* an anchor is the SLAM correction — ground truth — so no
odometry increment ever ends at an anchor. An increment that *starts* at an anchor
(``bridge_anchors=True``, the default) is raw wheel motion: the segment's poses are the anchor
composed with raw odometry, and the motion model uses only the relative motion (δrot1, δtrans,
δrot2), which is the same in any frame; dropping it
(``bridge_anchors=False``: consecutive non-anchor lines only) loses the wheel motion between a
scan and the next ``ODOM`` line (on the Intel log a median 2.5 cm and 0.03 rad per scan).

**Out-of-order timestamps: file order is kept, stamps are clamped.** Each record's ``stamp`` is
``max(ipc_timestamp, previous stamp)``; the raw values stay in ``ipc_timestamp`` and
``logger_timestamp``. Why not sort within a reorder window: the ``ODOM`` poses form a
dead-reckoning chain *in file order* (each line integrates the wheels since the line before), and
the Intel log's backward stamps (up to 0.9 s, 4 scans and ~700 ODOM lines) are jitter of the
stamping, not reordered messages — sorting them would reorder the chain and invent back-and-forth
motion. Anchors have no time of their own: they take the stamp of the scan they follow.
"""

from __future__ import annotations

import gzip
import io
import math
import re
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from filters.geometry import compose, relative
from filters.messages import LaserScan, OdometryIncrement

NO_RETURN = 80.0
"""Readings at or above this (m) are "no return": the SICK LMS's code in these logs is 81.83 m."""

USABLE_RANGE = 20.0
"""Default maximum range (m) of the converted scans. In the Intel log 99.9 % of the real returns
are below 21 m (the longest is 25.4 m); beyond ~20 m a 1° heading error moves a beam end point by
35 cm and more, so those few readings are treated as max-range readings ("no information")."""

ANCHOR_STAMP = 1e-6
"""An ``ODOM`` line after a scan stamped below this (s) is an anchor (zero or denormal stamp)."""

ANCHOR_POSE_TOLERANCE = 1e-6

SKIPPED_TYPES = frozenset(
    {
        "PARAM",
        "NEFF",
        "SYNC",
        "TRUEPOS",
        "RLASER",
        "ROBOTLASER1",
        "ROBOTLASER2",
        "RAWLASER1",
        "RAWLASER2",
        "RAWLASER3",
        "RAWLASER4",
        "LASER1",
        "LASER2",
        "LASER3",
        "LASER4",
        "SONAR",
        "BUMPER",
        "GPSNMEA",
        "GPSNMEA-GGA",
        "GPSNMEA-RMC",
        "ARM",
        "VECTORMOVE",
        "ROBOTVELOCITY",
        "FOLLOWTRAJECTORY",
        "BASEVELOCITY",
        "IMU",
        "SCANMARK",
        "POSITIONLASER",
        "POSITIONLASER_ID",
        "MARKER",
        "OLDLASER",
    }
)
"""Common CARMEN message types that are skipped (counted by name). Unknown types are skipped too."""

_ODOM_FIELDS = 10
#: Limits no real log crosses (the Intel log's largest are 0.9 s back, and 0.22 m and 0.28 rad
#: between consecutive ODOM lines): beyond them the lines are out of order or a pose is corrupt,
#: and a filter fed them ends metres off with nothing said.
MAX_BACKWARD_S = 5.0
MAX_ODOM_STEP_M = 2.0
MAX_ODOM_STEP_RAD = 1.5
#: What a message type looks like (``FLASER``, ``ROBOTLASER1``, ``PARAM``): anything else at the
#: start of a line is binary data or a damaged file, not a type to skip.
_MESSAGE_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")
_FLASER_TAIL = 9  # x y θ odom_x odom_y odom_θ ipc_timestamp ipc_hostname logger_timestamp


class CarmenLogError(ValueError):
    """A log line that cannot be read; the message names the file and the (1-based) line."""

    def __init__(self, path: str | Path, line: int, reason: str) -> None:
        super().__init__(f"{path}:{line}: {reason}")
        self.path = str(path)
        self.line = line
        self.reason = reason


@dataclass(frozen=True)
class FLaserRecord:
    """One ``FLASER`` line: raw ranges (m, as logged) and the pose fields.

    In a corrected log ``pose`` (and ``odom_pose``) is the SLAM-corrected pose: ground truth, for
    scoring and mapping only.
    """

    line: int
    ranges: NDArray[np.float64]
    pose: NDArray[np.float64]
    odom_pose: NDArray[np.float64]
    ipc_timestamp: float
    hostname: str
    logger_timestamp: float
    stamp: float


@dataclass(frozen=True)
class OdomRecord:
    """One ``ODOM`` line. ``anchor``: a re-anchoring line of a corrected log (see module docstring)."""

    line: int
    pose: NDArray[np.float64]
    tv: float
    rv: float
    accel: float
    ipc_timestamp: float
    hostname: str
    logger_timestamp: float
    stamp: float
    anchor: bool


Record = FLaserRecord | OdomRecord


@dataclass
class ReaderStats:
    """What a pass over a log read, skipped and repaired."""

    lines: int = 0
    flaser: int = 0
    odom: int = 0
    anchors: int = 0
    anchors_by_stamp: int = 0
    anchors_by_pose: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    bad_lines: int = 0
    bad_examples: list[str] = field(default_factory=list)
    clamped_stamps: int = 0
    clamped_flaser: int = 0
    max_backward_s: float = 0.0

    def as_dict(self) -> dict[str, object]:
        return {
            "lines": self.lines,
            "flaser": self.flaser,
            "odom": self.odom,
            "anchors": self.anchors,
            "anchors_by_stamp": self.anchors_by_stamp,
            "anchors_by_pose": self.anchors_by_pose,
            "skipped": dict(sorted(self.skipped.items())),
            "bad_lines": self.bad_lines,
            "bad_examples": list(self.bad_examples),
            "clamped_stamps": self.clamped_stamps,
            "clamped_flaser": self.clamped_flaser,
            "max_backward_s": self.max_backward_s,
        }


class CarmenReader:
    """Streams the ``FLASER`` and ``ODOM`` records of a CARMEN log (plain or gzip), in file order.

    Iterate it (each iteration re-reads the file and resets :attr:`stats`)::

        reader = CarmenReader("intel-corrected.log.gz")
        for record in reader: ...
        reader.stats.skipped["NEFF"]

    Args:
        path: the log; gzip is recognised by its magic bytes, whatever the name.
        skip_bad: skip and count unreadable lines instead of raising :class:`CarmenLogError`.
    """

    def __init__(self, path: str | Path, skip_bad: bool = False) -> None:
        self.path = Path(path)
        self.skip_bad = bool(skip_bad)
        self.stats = ReaderStats()
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: CARMEN log not found")

    def _open(self) -> IO[str]:
        with open(self.path, "rb") as probe:
            magic = probe.read(2)
        if magic == b"\x1f\x8b":
            return io.TextIOWrapper(gzip.open(self.path, "rb"), encoding="ascii", errors="replace")
        return open(self.path, encoding="ascii", errors="replace")

    def __iter__(self) -> Iterator[Record]:
        self.stats = stats = ReaderStats()
        last_stamp = -math.inf
        last_scan: FLaserRecord | None = None  # the scan an anchor may follow
        last_odom: OdomRecord | None = None  # the dead-reckoning chain's last pose
        number = 0
        with self._open() as stream:
            while True:
                try:
                    text = stream.readline()
                except (EOFError, OSError, gzip.BadGzipFile) as exc:
                    reason = f"compressed stream is corrupt or truncated after this line ({exc})"
                    self._bad(number + 1, reason)
                    return
                if not text:
                    return
                number += 1
                stats.lines = number
                tokens = text.split()
                if not tokens:
                    stats.skipped["<blank>"] += 1
                    continue
                kind = tokens[0]
                if kind.startswith("#"):
                    stats.skipped["#"] += 1
                    continue
                if kind not in ("FLASER", "ODOM"):
                    if _MESSAGE_NAME.match(kind):
                        stats.skipped[kind] += 1
                    else:
                        shown = kind if len(kind) <= 20 else kind[:20] + "…"
                        self._bad(number, f"not a CARMEN line: it starts with {shown!r} (binary data, a damaged file)")
                    continue
                truncated = not text.endswith("\n")
                try:
                    if kind == "FLASER":
                        record: Record = self._flaser(tokens, number, last_stamp)
                    else:
                        record = self._odom(tokens, number, last_stamp, last_scan)
                        self._check_chain(record, last_odom)
                    self._check_order(record, last_stamp)
                except CarmenLogError as exc:
                    if truncated:
                        exc = CarmenLogError(self.path, number, f"truncated line (no end of line): {exc.reason}")
                    self._bad(number, exc.reason, exc)
                    continue
                if isinstance(record, FLaserRecord):
                    stats.flaser += 1
                    last_scan = record
                    stats.clamped_flaser += record.stamp > record.ipc_timestamp
                else:
                    stats.odom += 1
                    last_odom = record
                    if record.anchor:
                        stats.anchors += 1
                        stats.anchors_by_stamp += record.ipc_timestamp < ANCHOR_STAMP
                        stats.anchors_by_pose += record.ipc_timestamp >= ANCHOR_STAMP
                    last_scan = None
                if not (isinstance(record, OdomRecord) and record.anchor) and record.stamp > record.ipc_timestamp:
                    stats.clamped_stamps += 1
                    stats.max_backward_s = max(stats.max_backward_s, record.stamp - record.ipc_timestamp)
                last_stamp = record.stamp
                yield record

    def _check_order(self, record: Record, last_stamp: float) -> None:
        """A stamp more than :data:`MAX_BACKWARD_S` before the line before it: lines out of order."""
        if isinstance(record, OdomRecord) and record.anchor:
            return  # an anchor's own stamp means nothing (see the module docstring)
        back = last_stamp - record.ipc_timestamp
        if back > MAX_BACKWARD_S:
            raise CarmenLogError(
                self.path, record.line,
                f"its stamp {record.ipc_timestamp:.3f} s is {back:.1f} s before the line before it (more than "
                f"{MAX_BACKWARD_S:g} s back): the lines are out of order",
            )

    def _check_chain(self, record: OdomRecord, last: OdomRecord | None) -> None:
        """A dead-reckoned ``ODOM`` pose that jumps from the one before by more than a robot moves
        between two lines (:data:`MAX_ODOM_STEP_M`, :data:`MAX_ODOM_STEP_RAD`). The jump *into* an
        anchor is the SLAM correction and is not asked."""
        if last is None or record.anchor:
            return
        dx, dy, dt = (record.pose - last.pose).tolist()
        step = math.hypot(dx, dy)
        turn = abs(math.remainder(dt, math.tau))
        if step > MAX_ODOM_STEP_M or turn > MAX_ODOM_STEP_RAD:
            raise CarmenLogError(
                self.path, record.line,
                f"the odometry pose jumps {step:.2f} m and {turn:.2f} rad from line {last.line} (limits "
                f"{MAX_ODOM_STEP_M:g} m, {MAX_ODOM_STEP_RAD:g} rad): lines out of order, or a corrupt pose",
            )

    def _bad(self, number: int, reason: str, exc: CarmenLogError | None = None) -> None:
        error = exc if exc is not None else CarmenLogError(self.path, number, reason)
        if not self.skip_bad:
            raise error
        self.stats.bad_lines += 1
        if len(self.stats.bad_examples) < 10:
            self.stats.bad_examples.append(str(error))

    def _number(self, token: str, number: int, what: str) -> float:
        try:
            value = float(token)
        except ValueError:
            raise CarmenLogError(self.path, number, f"{what} is not a number: {token!r}") from None
        if not math.isfinite(value):
            raise CarmenLogError(self.path, number, f"{what} is not finite: {token!r}")
        return value

    def _numbers(self, tokens: list[str], number: int, what: str) -> NDArray[np.float64]:
        try:
            values = np.array(tokens, dtype=np.float64)
        except ValueError:
            for k, token in enumerate(tokens):  # name the first offender
                self._number(token, number, f"{what} {k + 1}")
            raise  # pragma: no cover - one of them failed
        if not np.all(np.isfinite(values)):
            k = int(np.flatnonzero(~np.isfinite(values))[0])
            raise CarmenLogError(self.path, number, f"{what} {k + 1} is not finite: {tokens[k]!r}")
        return values

    def _flaser(self, tokens: list[str], number: int, last_stamp: float) -> FLaserRecord:
        if len(tokens) < 2:
            raise CarmenLogError(self.path, number, "FLASER line ends before its range count")
        count_token = tokens[1]
        if not count_token.isdigit():
            raise CarmenLogError(
                self.path, number, f"FLASER range count is not a non-negative integer: {count_token!r}"
            )
        n = int(count_token)
        found = len(tokens) - 2 - _FLASER_TAIL
        if found != n:
            raise CarmenLogError(
                self.path,
                number,
                f"FLASER declares {n} ranges but the line holds {len(tokens) - 2} fields after the count "
                f"({found} ranges + {_FLASER_TAIL} pose/time fields would be needed for {found}); "
                "the count does not match, or the line is truncated",
            )
        ranges = self._numbers(tokens[2 : 2 + n], number, "FLASER range")
        if np.any(ranges < 0):
            k = int(np.flatnonzero(ranges < 0)[0])
            raise CarmenLogError(self.path, number, f"FLASER range {k + 1} is negative: {tokens[2 + k]!r}")
        tail = tokens[2 + n :]
        poses = self._numbers(tail[:6], number, "FLASER pose field")
        ipc = self._number(tail[6], number, "FLASER ipc_timestamp")
        logger = self._number(tail[8], number, "FLASER logger_timestamp")
        ranges.flags.writeable = False
        pose, odom = poses[:3].copy(), poses[3:].copy()
        pose.flags.writeable = odom.flags.writeable = False
        return FLaserRecord(number, ranges, pose, odom, ipc, tail[7], logger, max(ipc, last_stamp))

    def _odom(self, tokens: list[str], number: int, last_stamp: float, last_scan: FLaserRecord | None) -> OdomRecord:
        if len(tokens) != _ODOM_FIELDS:
            hint = " (truncated line?)" if len(tokens) < _ODOM_FIELDS else ""
            raise CarmenLogError(self.path, number, f"ODOM needs {_ODOM_FIELDS} fields, found {len(tokens)}{hint}")
        values = self._numbers(tokens[1:7], number, "ODOM field")
        ipc = self._number(tokens[7], number, "ODOM ipc_timestamp")
        logger = self._number(tokens[9], number, "ODOM logger_timestamp")
        pose = values[:3].copy()
        pose.flags.writeable = False
        anchor = False
        if last_scan is not None:
            by_stamp = abs(ipc) < ANCHOR_STAMP
            by_pose = bool(np.all(np.abs(pose - last_scan.pose) <= ANCHOR_POSE_TOLERANCE))
            anchor = by_stamp or by_pose
        stamp = last_scan.stamp if anchor and last_scan is not None else max(ipc, last_stamp)
        return OdomRecord(
            number, pose, float(values[3]), float(values[4]), float(values[5]), ipc, tokens[8], logger, stamp, anchor
        )


# ---------------------------------------------------------------------- conversion to messages
def beam_angles(n: int) -> tuple[float, float]:
    """``(angle_min, angle_increment)`` of an ``n``-beam 180° front laser in CARMEN's convention:
    beams right to left from −90°; 180 (or 360) beams step by 180°/n, so the last is at +89°
    (+89.5°); 181 (or 361) beams include both ends."""
    if n < 2:
        raise ValueError(f"a scan needs at least 2 beams, got {n}")
    step = math.pi / (n - 1) if n % 2 == 1 else math.pi / n
    return -math.pi / 2.0, step


def laser_scan(
    record: FLaserRecord,
    max_range: float = USABLE_RANGE,
    no_return: float = NO_RETURN,
    angle_min: float | None = None,
    angle_increment: float | None = None,
) -> LaserScan:
    """The scan as the filter's :class:`LaserScan`: "no return" readings (≥ ``no_return``) and
    readings beyond ``max_range`` become ``max_range`` (a max-range reading). Angles default to
    :func:`beam_angles`."""
    if not (math.isfinite(max_range) and max_range > 0):
        raise ValueError(f"max_range must be a positive number, got {max_range!r}")
    default_min, default_step = beam_angles(record.ranges.size)
    ranges = np.where(record.ranges >= no_return, max_range, np.minimum(record.ranges, max_range))
    return LaserScan(
        stamp=record.stamp,
        angle_min=default_min if angle_min is None else float(angle_min),
        angle_increment=default_step if angle_increment is None else float(angle_increment),
        range_max=float(max_range),
        ranges=ranges,
    )


def odometry_increments(records: Iterable[Record], bridge_anchors: bool = True) -> Iterator[OdometryIncrement]:
    """Raw wheel-odometry increments between consecutive ``ODOM`` lines (see the module docstring:
    never into an anchor; out of one only with ``bridge_anchors``)."""
    for item in _odometry_and_scans(records, bridge_anchors):
        if isinstance(item, OdometryIncrement):
            yield item


def _odometry_and_scans(records: Iterable[Record], bridge_anchors: bool) -> Iterator[OdometryIncrement | FLaserRecord]:
    previous: OdomRecord | None = None
    for record in records:
        if isinstance(record, FLaserRecord):
            yield record
            continue
        if record.anchor:
            # The jump into an anchor is the SLAM correction: ground truth, never an increment.
            previous = record if bridge_anchors else None
            continue
        if previous is not None:
            yield OdometryIncrement(previous.stamp, record.stamp, previous.pose, record.pose)
        previous = record


def chain_increments(increments: Iterable[OdometryIncrement]) -> OdometryIncrement | None:
    """One increment with the same relative motion as a sequence of them, whatever frame each is
    in (their relative motions are composed); ``None`` for no increment."""
    start: OdometryIncrement | None = None
    pose: NDArray[np.float64] | None = None
    last: OdometryIncrement | None = None
    for inc in increments:
        if start is None:
            start = inc
            pose = np.asarray(inc.pose_before, dtype=np.float64)
        pose = compose(pose, relative(inc.pose_before, inc.pose))
        last = inc
    if start is None or last is None or pose is None:
        return None
    return OdometryIncrement(start.stamp_before, last.stamp, np.asarray(start.pose_before, dtype=np.float64), pose)


@dataclass(frozen=True)
class ScanStep:
    """One scan of a log with the odometry since the previous scan.

    ``increments``: the raw odometry increments since the previous scan, one per ``ODOM`` line (a
    robot predicts with each as it arrives); ``odometry``: the same chained into one (``None``
    when there was none), as amcl accumulates odometry between laser updates.
    ``corrected_pose``: the log's pose of the scan — ground truth, for scoring only.
    """

    index: int
    line: int
    scan: LaserScan
    increments: tuple[OdometryIncrement, ...]
    odometry: OdometryIncrement | None
    corrected_pose: NDArray[np.float64]

    @property
    def n_increments(self) -> int:
        return len(self.increments)


def scan_steps(
    records: Iterable[Record],
    max_range: float = USABLE_RANGE,
    no_return: float = NO_RETURN,
    bridge_anchors: bool = True,
) -> Iterator[ScanStep]:
    """The log as the filter replays it: for each scan, predict with ``increments`` (or the chained
    ``odometry``), then update with ``scan``; ``corrected_pose`` is kept aside for scoring."""
    pending: list[OdometryIncrement] = []
    index = 0
    for item in _odometry_and_scans(records, bridge_anchors):
        if isinstance(item, OdometryIncrement):
            pending.append(item)
            continue
        yield ScanStep(
            index,
            item.line,
            laser_scan(item, max_range, no_return),
            tuple(pending),
            chain_increments(pending),
            item.pose,
        )
        pending = []
        index += 1
