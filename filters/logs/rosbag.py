"""ROS 2 bags (rosbag2, sqlite3 or MCAP storage) read into the filter's messages, and CARMEN logs
written as ROS 2 bags; through ``rosbags`` (pure Python, no ROS installation).

**What a bag must hold** (topic names are arguments; the defaults in brackets):

* the laser, ``sensor_msgs/msg/LaserScan`` [``/scan``]: readings that are not finite, below
  ``range_min`` or above ``range_max`` become max-range readings ("no information"), as do
  readings beyond the usable range (the CARMEN reader's rule); the scan's ``range_max`` is the
  smaller of the message's and the usable range;
* the odometry, ``nav_msgs/msg/Odometry`` [``/odom``], or ``tf2_msgs/msg/TFMessage`` (``/tf``)
  from which the transform ``odom_frame`` → ``base_frame`` [``odom`` → ``base_link``] is taken:
  an increment between each two consecutive odometry poses, as the CARMEN reader makes one per
  ``ODOM`` line;
* optionally the ground truth, ``geometry_msgs/msg/PoseStamped``,
  ``geometry_msgs/msg/PoseWithCovarianceStamped`` or ``nav_msgs/msg/Odometry``
  [``/ground_truth``]: each scan is scored against the truth pose nearest its stamp, which must
  lie within ``truth_tolerance`` of it (scans of equal stamps take truth poses of equal stamps
  in the bag's order) — kept apart from the messages, for scoring only.

Messages are taken in the bag's order (its receive times) and stamped with their header stamps,
which must not go back in time on any topic. A missing topic, a topic of another type, a header
clock that goes backwards, or a scan without truth raise :class:`BagLogError` naming the topic.

**CARMEN → bag** (:func:`write_carmen_bag`): each ``FLASER`` becomes a scan (no-return readings
as +inf, ``range_max`` the no-return code), each non-anchor ``ODOM`` line an odometry pose and
each scan's corrected pose a ``PoseStamped`` on the truth topic. A bag's odometry is one
continuous frame, as a real robot's is, so the raw poses are chained through the anchors: the
pose after an anchor is the pose before it moved by the raw motion out of the anchor (the
motion of ``bridge_anchors=True``; the SLAM correction *into* an anchor is not motion and is
left out, as the CARMEN reader leaves it out). Replayed, the bag gives the CARMEN path's
increments up to rounding (ROS ranges are float32, angles travel as quaternions).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.geometry import compose, relative
from filters.logs.carmen import NO_RETURN, USABLE_RANGE, CarmenReader, FLaserRecord, ScanStep, beam_angles
from filters.logs.carmen import chain_increments as _chain
from filters.messages import LaserScan, OdometryIncrement

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_WITH_COVARIANCE = "geometry_msgs/msg/PoseWithCovarianceStamped"
TRUTH_TYPES = (POSE_STAMPED, POSE_WITH_COVARIANCE, ODOMETRY)
STORAGES = ("sqlite3", "mcap")


class BagLogError(ValueError):
    """A bag that cannot be replayed; the message names the bag and the topic."""


@dataclass(frozen=True)
class BagTopics:
    """Where a bag's laser, odometry and ground truth are (``truth`` None: no ground truth)."""

    scan: str = "/scan"
    odometry: str = "/odom"
    truth: str | None = "/ground_truth"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    truth_tolerance: float = 0.05


@dataclass
class BagStats:
    """What a pass over a bag read."""

    topics: dict[str, str] = field(default_factory=dict)
    scans: int = 0
    odometry: int = 0
    truth: int = 0
    storage: str = ""

    def as_dict(self) -> dict[str, object]:
        return {
            "storage": self.storage,
            "topics": dict(self.topics),
            "scans": self.scans,
            "odometry": self.odometry,
            "truth": self.truth,
        }


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` is a ROS 2 bag: a folder with ``metadata.yaml``, or an ``.mcap``/``.db3`` file."""
    path = Path(path)
    return (path / "metadata.yaml").is_file() if path.is_dir() else path.suffix in (".mcap", ".db3")


# ---------------------------------------------------------------------- reading
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _stamp(header: Any) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _yaw(q: Any) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _planar(pose: Any) -> NDArray[np.float64]:
    """(x, y, yaw) of a ``geometry_msgs/Pose``."""
    return np.array([pose.position.x, pose.position.y, _yaw(pose.orientation)], dtype=np.float64)


def _scan(message: Any, max_range: float) -> LaserScan:
    ranges = np.asarray(message.ranges, dtype=np.float64)
    usable = min(float(message.range_max), float(max_range)) if message.range_max > 0 else float(max_range)
    with np.errstate(invalid="ignore"):
        invalid = ~np.isfinite(ranges) | (ranges < message.range_min) | (ranges > message.range_max)
    ranges = np.where(invalid, usable, np.minimum(ranges, usable))
    return LaserScan(
        stamp=_stamp(message.header),
        angle_min=float(message.angle_min),
        angle_increment=float(message.angle_increment),
        range_max=usable,
        ranges=ranges,
    )


def _frame(name: str) -> str:
    return name.lstrip("/")


class _Clock:
    """Each topic's header stamps, which must not go back in time."""

    def __init__(self, bag: Path) -> None:
        self.bag = bag
        self.last: dict[str, float] = {}
        self.count: dict[str, int] = {}

    def check(self, topic: str, stamp: float) -> None:
        k = self.count.get(topic, 0) + 1
        self.count[topic] = k
        last = self.last.get(topic, -math.inf)
        if stamp < last:
            raise BagLogError(
                f"{self.bag}: topic {topic}: the clock goes backwards at message {k}: header stamp "
                f"{stamp:.9f} s after {last:.9f} s (the messages' header stamps must not decrease)"
            )
        self.last[topic] = stamp


def _connections(reader: Any, bag: Path, topics: BagTopics) -> dict[str, Any]:
    """The connection of each topic used, checked for presence and type."""
    by_topic = {c.topic: c for c in reader.connections}
    listing = ", ".join(f"{t} ({c.msgtype})" for t, c in sorted(by_topic.items())) or "none"
    wanted = {
        "scan": (topics.scan, (LASER_SCAN,), "--scan-topic"),
        "odometry": (topics.odometry, (ODOMETRY, TF_MESSAGE), "--odom-topic"),
    }
    if topics.truth:
        wanted["truth"] = (topics.truth, TRUTH_TYPES, "--truth-topic")
    found = {}
    for role, (topic, types, flag) in wanted.items():
        connection = by_topic.get(topic)
        if connection is None:
            raise BagLogError(f"{bag}: no topic {topic} for the {role} (name it with {flag}); the bag has: {listing}")
        if connection.msgtype not in types:
            raise BagLogError(
                f"{bag}: topic {topic} is {connection.msgtype}, the {role} must be {' or '.join(types)}"
            )
        found[role] = connection
    return found


def _bag_messages(path: Path, topics: BagTopics, stats: BagStats) -> Iterator[tuple[str, Any]]:
    """(role, message) in the bag's order, header clocks checked."""
    from rosbags.highlevel import AnyReader

    clock = _Clock(path)
    odom_frame, base_frame = _frame(topics.odom_frame), _frame(topics.base_frame)
    try:
        with AnyReader([path], default_typestore=_typestore()) as reader:
            found = _connections(reader, path, topics)
            role_of = {c.id: role for role, c in found.items()}
            stats.topics = {role: f"{c.topic} ({c.msgtype})" for role, c in found.items()}
            stats.storage = _storage_of(path)
            for connection, _, raw in reader.messages(connections=list(found.values())):
                role = role_of[connection.id]
                message = reader.deserialize(raw, connection.msgtype)
                if connection.msgtype == TF_MESSAGE:
                    for transform in message.transforms:
                        if (_frame(transform.header.frame_id), _frame(transform.child_frame_id)) == (
                            odom_frame,
                            base_frame,
                        ):
                            clock.check(connection.topic, _stamp(transform.header))
                            yield role, transform
                    continue
                clock.check(connection.topic, _stamp(message.header))
                yield role, message
    except BagLogError:
        raise
    except Exception as exc:  # rosbags' own errors: unreadable storage, bad metadata, bad CDR
        if isinstance(exc, FileNotFoundError) and not path.exists():
            raise BagLogError(f"{path}: no such bag") from exc
        raise BagLogError(f"{path}: cannot read the bag ({type(exc).__name__}: {exc})") from exc


def _storage_of(path: Path) -> str:
    suffixes = sorted(p.suffix for p in path.iterdir()) if path.is_dir() else [path.suffix]
    names = {".mcap": "mcap", ".db3": "sqlite3"}
    return next((names[s] for s in suffixes if s in names), "")


def _odometry_pose(message: Any) -> NDArray[np.float64]:
    if hasattr(message, "transform"):  # a TransformStamped of /tf
        t, q = message.transform.translation, message.transform.rotation
        return np.array([t.x, t.y, _yaw(q)], dtype=np.float64)
    return _planar(message.pose.pose)


def _truth_pose(message: Any) -> NDArray[np.float64]:
    pose = message.pose
    return _planar(pose.pose if hasattr(pose, "pose") else pose)


def read_bag(
    path: str | Path, topics: BagTopics = BagTopics(), max_range: float = USABLE_RANGE
) -> tuple[list[ScanStep], BagStats]:
    """The bag as the filter replays it (:class:`filters.logs.carmen.ScanStep`, one per scan) and
    what was read. Without a truth topic each step's ``corrected_pose`` is NaN."""
    if not (math.isfinite(max_range) and max_range > 0):
        raise ValueError(f"max_range must be a positive number, got {max_range!r}")
    path = Path(path)
    stats = BagStats()
    scans: list[LaserScan] = []
    increments: list[list[OdometryIncrement]] = []
    pending: list[OdometryIncrement] = []
    truth_stamps: list[float] = []
    truth_poses: list[NDArray[np.float64]] = []
    previous: tuple[float, NDArray[np.float64]] | None = None
    for role, message in _bag_messages(path, topics, stats):
        if role == "scan":
            scans.append(_scan(message, max_range))
            increments.append(pending)
            pending = []
        elif role == "odometry":
            stats.odometry += 1
            stamp, pose = _stamp(message.header), _odometry_pose(message)
            if previous is not None:
                pending.append(OdometryIncrement(previous[0], stamp, previous[1], pose))
            previous = (stamp, pose)
        else:
            truth_stamps.append(_stamp(message.header))
            truth_poses.append(_truth_pose(message))
    stats.scans, stats.truth = len(scans), len(truth_stamps)
    if not scans:
        raise BagLogError(f"{path}: topic {topics.scan} holds no message")
    if stats.odometry == 0:
        raise BagLogError(
            f"{path}: topic {topics.odometry} holds no odometry ({topics.odom_frame} → {topics.base_frame})"
        )
    truth = _truth_at_scans(path, topics, scans, truth_stamps, truth_poses)
    steps = [
        ScanStep(k, k + 1, scan, tuple(incs), _chain(incs), truth[k])
        for k, (scan, incs) in enumerate(zip(scans, increments, strict=True))
    ]
    return steps, stats


def _truth_at_scans(
    path: Path,
    topics: BagTopics,
    scans: list[LaserScan],
    stamps: list[float],
    poses: list[NDArray[np.float64]],
) -> NDArray[np.float64]:
    """Each scan's truth: the truth pose nearest its stamp (NaN rows without a truth topic)."""
    if not topics.truth:
        return np.full((len(scans), 3), np.nan)
    if not stamps:
        raise BagLogError(f"{path}: topic {topics.truth} holds no message")
    times = np.asarray(stamps)
    table = np.asarray(poses)
    out = np.empty((len(scans), 3))
    used = -1
    for k, scan in enumerate(scans):
        i = int(np.searchsorted(times, scan.stamp))
        near = [j for j in (i - 1, i) if 0 <= j < times.size]
        j = min(near, key=lambda j: abs(times[j] - scan.stamp))
        # Scans of equal stamps (a log's clamped clock) take the truth poses of equal stamps in order.
        if j <= used and used + 1 < times.size and times[used + 1] == times[j]:
            j = used + 1
        used = j
        if abs(times[j] - scan.stamp) > topics.truth_tolerance:
            raise BagLogError(
                f"{path}: topic {topics.truth}: no pose within {topics.truth_tolerance} s of scan {k + 1} "
                f"(stamped {scan.stamp:.6f} s; the nearest is {times[j]:.6f} s)"
            )
        out[k] = table[j]
    return out


# ---------------------------------------------------------------------- writing
def _time(ts: Any, stamp: float) -> Any:
    ns = round(stamp * 1e9)
    return ts.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(ts: Any, stamp: float, frame: str) -> Any:
    return ts.types["std_msgs/msg/Header"](stamp=_time(ts, stamp), frame_id=frame)


def _ros_pose(ts: Any, pose: NDArray[np.float64]) -> Any:
    point = ts.types["geometry_msgs/msg/Point"](x=float(pose[0]), y=float(pose[1]), z=0.0)
    return ts.types["geometry_msgs/msg/Pose"](position=point, orientation=_ros_quaternion(ts, float(pose[2])))


def _ros_quaternion(ts: Any, theta: float) -> Any:
    return ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(0.5 * theta), w=math.cos(0.5 * theta))


def _ros_scan(ts: Any, record: FLaserRecord) -> Any:
    angle_min, step = beam_angles(record.ranges.size)
    ranges = np.where(record.ranges >= NO_RETURN, np.inf, record.ranges).astype(np.float32)
    return ts.types[LASER_SCAN](
        header=_header(ts, record.stamp, "base_laser"),
        angle_min=angle_min,
        angle_max=angle_min + step * (record.ranges.size - 1),
        angle_increment=step,
        time_increment=0.0,
        scan_time=0.0,
        range_min=0.0,
        range_max=NO_RETURN,
        ranges=ranges,
        intensities=np.zeros(0, dtype=np.float32),
    )


def _ros_odometry(ts: Any, stamp: float, pose: NDArray[np.float64], as_tf: bool, frames: tuple[str, str]) -> Any:
    if as_tf:
        translation = ts.types["geometry_msgs/msg/Vector3"](x=float(pose[0]), y=float(pose[1]), z=0.0)
        transform = ts.types["geometry_msgs/msg/Transform"](
            translation=translation, rotation=_ros_quaternion(ts, float(pose[2]))
        )
        stamped = ts.types["geometry_msgs/msg/TransformStamped"](
            header=_header(ts, stamp, frames[0]), child_frame_id=frames[1], transform=transform
        )
        return ts.types[TF_MESSAGE](transforms=[stamped])
    zero = np.zeros(36, dtype=np.float64)
    vector = ts.types["geometry_msgs/msg/Vector3"]
    twist = ts.types["geometry_msgs/msg/Twist"](linear=vector(x=0.0, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=0.0))
    return ts.types[ODOMETRY](
        header=_header(ts, stamp, frames[0]),
        child_frame_id=frames[1],
        pose=ts.types["geometry_msgs/msg/PoseWithCovariance"](pose=_ros_pose(ts, pose), covariance=zero),
        twist=ts.types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=zero.copy()),
    )


def write_carmen_bag(
    log: str | Path,
    bag: str | Path,
    storage: str = "sqlite3",
    topics: BagTopics = BagTopics(),
    odometry_as_tf: bool = False,
    max_scans: int | None = None,
) -> dict[str, int]:
    """Write a CARMEN log (see the module docstring) as a ROS 2 bag folder ``bag`` (new) with
    ``storage`` ``"sqlite3"`` or ``"mcap"``; odometry on ``topics.odometry`` as
    ``nav_msgs/Odometry``, or with ``odometry_as_tf`` as ``/tf`` transforms. ``max_scans``: stop
    after that many scans. Returns the messages written per topic."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    if not topics.truth:
        raise ValueError("write_carmen_bag: a truth topic is needed for the corrected poses")
    ts = _typestore()
    frames = (_frame(topics.odom_frame), _frame(topics.base_frame))
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    counts = {topics.scan: 0, topics.odometry: 0, topics.truth: 0}
    last_ns = -1
    with Writer(Path(bag), version=9, storage_plugin=plugin) as writer:
        odometry_type = TF_MESSAGE if odometry_as_tf else ODOMETRY
        connections = {
            topics.scan: writer.add_connection(topics.scan, LASER_SCAN, typestore=ts),
            topics.odometry: writer.add_connection(topics.odometry, odometry_type, typestore=ts),
            topics.truth: writer.add_connection(topics.truth, POSE_STAMPED, typestore=ts),
        }

        def put(topic: str, stamp: float, message: Any) -> None:
            nonlocal last_ns
            last_ns = max(round(stamp * 1e9), last_ns + 1)  # strictly increasing: the file's order kept
            writer.write(connections[topic], last_ns, ts.serialize_cdr(message, message.__msgtype__))
            counts[topic] += 1

        for stamp, kind, pose, record in _carmen_stream(log):
            if kind == "scan":
                if max_scans is not None and counts[topics.scan] >= max_scans:
                    break
                put(topics.scan, stamp, _ros_scan(ts, record))
                truth = ts.types[POSE_STAMPED](header=_header(ts, stamp, "map"), pose=_ros_pose(ts, pose))
                put(topics.truth, stamp, truth)
            else:
                put(topics.odometry, stamp, _ros_odometry(ts, stamp, pose, odometry_as_tf, frames))
    return counts


def _carmen_stream(log: str | Path) -> Iterator[tuple[float, str, NDArray[np.float64], Any]]:
    """(stamp, "scan" | "odometry", pose, record) in file order: scans with their corrected pose,
    non-anchor ODOM lines with the pose of one continuous odometry frame (module docstring)."""
    chained: NDArray[np.float64] | None = None  # the continuous frame's latest pose
    previous: NDArray[np.float64] | None = None  # the raw pose the next motion starts from
    for record in CarmenReader(log):
        if isinstance(record, FLaserRecord):
            yield record.stamp, "scan", np.asarray(record.pose, dtype=np.float64), record
            continue
        raw = np.asarray(record.pose, dtype=np.float64)
        if record.anchor:
            previous = raw  # motion goes on from here; the jump into it is no motion
            if chained is None:  # the log starts at an anchor: so does the continuous frame
                chained = raw.copy()
                yield record.stamp, "odometry", chained, record
            continue
        chained = raw.copy() if chained is None or previous is None else compose(chained, relative(previous, raw))
        previous = raw
        yield record.stamp, "odometry", chained, record
