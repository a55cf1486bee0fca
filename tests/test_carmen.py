"""The CARMEN log reader and its conversion to the filter's messages: synthetic logs written here
(fast), and the Intel Research Lab log where it is available (slow; skipped without it).

``write_synthetic_log`` is shared with test_mapping.py and test_replay_log.py: a robot driving
circles in a walled room, its scans ray-cast from the true poses (written as the "corrected"
poses), raw odometry that drifts (scale and heading bias) dead-reckoned from an anchor line after
every scan, as in a SLAM-corrected log.
"""

from __future__ import annotations

import gzip
import itertools
import math
import os
from pathlib import Path

import numpy as np
import pytest

from filters.geometry import compose, relative
from filters.logs.carmen import (
    CarmenLogError,
    CarmenReader,
    FLaserRecord,
    OdomRecord,
    beam_angles,
    chain_increments,
    laser_scan,
    odometry_increments,
    scan_steps,
)
from filters.maps import OccupancyGrid
from filters.raycast import cast_rays

ROOT = Path(__file__).resolve().parents[1]
INTEL_LOG = Path(os.environ.get("COOPMCL_INTEL_LOG", ROOT.parent / "shared/data/intel-lab-log/intel-corrected.log.gz"))
needs_intel_log = pytest.mark.skipif(
    not INTEL_LOG.is_file(),
    reason=f"the Intel Research Lab log is not shipped (no explicit licence); not found at {INTEL_LOG} "
    "(set COOPMCL_INTEL_LOG to its path)",
)
NO_RETURN_VALUE = 81.83
SENSOR_RANGE = 8.0


def room_grid(resolution: float = 0.05) -> OccupancyGrid:
    """A 7 m × 5 m walled room with two boxes (no symmetry), origin at (0, 0)."""
    h, w = int(5.0 / resolution), int(7.0 / resolution)
    data = np.zeros((h, w), dtype=np.int8)
    data[:3, :] = data[-3:, :] = data[:, :3] = data[:, -3:] = 100
    data[int(3.6 / resolution) : int(4.2 / resolution), int(1.0 / resolution) : int(1.5 / resolution)] = 100
    data[int(0.8 / resolution) : int(1.1 / resolution), int(5.0 / resolution) : int(6.2 / resolution)] = 100
    return OccupancyGrid(data, resolution, (0.0, 0.0), name="room")


def true_poses(n_scans: int) -> np.ndarray:
    """Scan poses on an ellipse around the room's centre, heading along it (~0.3 m per scan)."""
    phi = 0.17 * np.arange(n_scans)
    return np.stack([3.5 + 1.9 * np.cos(phi), 2.5 + 1.2 * np.sin(phi), phi + math.pi / 2], axis=1)


def write_synthetic_log(
    path: Path, n_scans: int = 40, seed: int = 0, odom_per_scan: int = 4, no_return_fraction: float = 0.03
) -> dict:
    """Write a corrected CARMEN log (gzip when ``path`` ends in .gz); return the truth used."""
    rng = np.random.default_rng(seed)
    grid = room_grid()
    poses = true_poses(n_scans)
    angles = -math.pi / 2 + math.radians(1.0) * np.arange(180)
    lines = [
        "# message formats defined: PARAM SYNC ODOM FLASER RLASER TRUEPOS",
        "PARAM robot_frontlaser_offset 0.0 nohost 0",
    ]
    raw_steps = []  # raw relative motion between consecutive ODOM lines, per scan interval
    t = 10.0

    def odom_line(p: np.ndarray, stamp: float) -> str:
        return f"ODOM {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} 0 0 0 {stamp:.6f} synth {stamp:.6f}"

    for k, pose in enumerate(poses):
        if k:
            # Raw odometry: the true motion of each sub-step, 4 % long and turning 0.01 rad too far,
            # dead-reckoned from the anchor (the corrected pose of the previous scan).
            before = poses[k - 1]
            odom = before.copy()
            interval = []
            for j in range(1, odom_per_scan + 1):
                f0, f1 = (j - 1) / odom_per_scan, j / odom_per_scan
                a = before + f0 * (pose - before)
                b = before + f1 * (pose - before)
                step = relative(a, b)
                step[:2] *= 1.04
                step[2] += 0.01
                odom = compose(odom, step)
                interval.append(step)
                t += 0.2
                lines.append(odom_line(odom, t))
            raw_steps.append(interval)
        ranges = cast_rays(grid.blocked, grid.resolution, grid.origin, pose[0], pose[1], pose[2] + angles, SENSOR_RANGE)
        ranges = ranges + rng.normal(0.0, 0.01, ranges.size)
        ranges[rng.random(ranges.size) < no_return_fraction] = NO_RETURN_VALUE
        fields = " ".join(f"{r:.3f}" for r in ranges)
        p = " ".join(f"{v:.6f}" for v in pose)
        lines.append(f"FLASER 180 {fields} {p} {p} {t:.6f} synth {t:.6f}")
        lines.append(f"ODOM {p} 0 0 0 0 synth 0")
        lines.append(f"NEFF {rng.uniform(10, 30):.4f}")
    text = "\n".join(lines) + "\n"
    if str(path).endswith(".gz"):
        with gzip.open(path, "wt") as f:
            f.write(text)
    else:
        path.write_text(text)
    return {"grid": grid, "poses": poses, "raw_steps": raw_steps, "lines": lines}


def write_lines(path: Path, lines: list[str], final_newline: bool = True) -> Path:
    path.write_text("\n".join(lines) + ("\n" if final_newline else ""))
    return path


# ---------------------------------------------------------------------- reading
def test_reader_streams_records_and_counts_skipped_types(tmp_path):
    truth = write_synthetic_log(tmp_path / "log.gz", n_scans=12)
    reader = CarmenReader(tmp_path / "log.gz")
    records = list(reader)
    scans = [r for r in records if isinstance(r, FLaserRecord)]
    odoms = [r for r in records if isinstance(r, OdomRecord)]
    assert len(scans) == 12 and reader.stats.flaser == 12
    assert len(odoms) == 11 * 4 + 12 and reader.stats.anchors == 12
    assert reader.stats.skipped == {"#": 1, "PARAM": 1, "NEFF": 12}
    np.testing.assert_allclose(np.array([s.pose for s in scans]), truth["poses"], atol=1e-6)
    assert all(s.ranges.size == 180 for s in scans)


def test_plain_and_gzip_logs_read_the_same(tmp_path):
    write_synthetic_log(tmp_path / "a.log.gz", n_scans=5)
    write_synthetic_log(tmp_path / "a.log", n_scans=5)
    gz, plain = list(CarmenReader(tmp_path / "a.log.gz")), list(CarmenReader(tmp_path / "a.log"))
    assert len(gz) == len(plain)
    for a, b in zip(gz, plain, strict=True):
        assert type(a) is type(b) and a.line == b.line and np.array_equal(a.pose, b.pose)


def test_unknown_and_other_common_types_are_skipped_not_errors(tmp_path):
    log = write_lines(
        tmp_path / "log",
        [
            "SYNC foo",
            "TRUEPOS 1 2 3 4 5 6 7 h 7",
            "RLASER 2 1 1 0 0 0 0 0 0 1 h 1",
            "ROBOTLASER1 0 -1.57 3.14 0.01 80 0.1 0 2 1 1 0 0 0 0 0 0 0 0 0 0 1 h 1",
            "WEIRDTYPE x y",
            "",
            "ODOM 0 0 0 0 0 0 1.0 h 1.0",
        ],
    )
    reader = CarmenReader(log)
    assert len(list(reader)) == 1
    assert reader.stats.skipped == {
        "SYNC": 1,
        "TRUEPOS": 1,
        "RLASER": 1,
        "ROBOTLASER1": 1,
        "WEIRDTYPE": 1,
        "<blank>": 1,
    }


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ("FLASER 3 1.0 2.0 0 0 0 0 0 0 5.0 h 5.0", r":3: FLASER declares 3 ranges"),  # count does not match
        ("FLASER 2 1.0 2.0 0 0 0 0 0 0 5.0 h 5.0 9", r":3: FLASER declares 2 ranges"),
        ("FLASER 2 1.0 abc 0 0 0 0 0 0 5.0 h 5.0", r":3: FLASER range 2 is not a number: 'abc'"),
        ("FLASER 2 1.0 2.0 0 0 zero 0 0 0 5.0 h 5.0", r":3: FLASER pose field 3 is not a number"),
        ("FLASER x 1.0 2.0 0 0 0 0 0 0 5.0 h 5.0", r":3: FLASER range count is not"),
        ("ODOM 1 2 3 0 0 0 5.0 h", r":3: ODOM needs 10 fields, found 9 \(truncated line\?\)"),
        ("ODOM 1 2 nan 0 0 0 5.0 h 5.0", r":3: ODOM field 3 is not finite"),
        ("ODOM 1 2 3 0 0 0 later h 5.0", r":3: ODOM ipc_timestamp is not a number"),
        ("FLASER 2 1.0 -2.0 0 0 0 0 0 0 5.0 h 5.0", r":3: FLASER range 2 is negative: '-2.0'"),
        ("\x00\x07\xff\xfeBINARY 12 9", r":3: not a CARMEN line: it starts with '\\x00"),
        ("ODOM 0.05 0 0 0 0 0 -9.0 h -9.0", r":3: its stamp -9.000 s is 10.0 s before the line before it"),
        ("ODOM 3.0 0 0 0 0 0 2.0 h 2.0", r":3: the odometry pose jumps 3.00 m and 0.00 rad from line 2"),
        ("ODOM 0 0 2.0 0 0 0 2.0 h 2.0", r":3: the odometry pose jumps 0.00 m and 2.00 rad from line 2"),
    ],
)
def test_bad_lines_name_the_file_and_line_or_are_skipped_and_counted(tmp_path, bad, match):
    good = "ODOM 0 0 0 0 0 0 1.0 h 1.0"
    log = write_lines(tmp_path / "bad.log", ["# header", good, bad, "ODOM 0.1 0 0 0 0 0 6.0 h 6.0"])
    with pytest.raises(CarmenLogError, match=match) as info:
        list(CarmenReader(log))
    assert info.value.line == 3 and "bad.log" in str(info.value)
    reader = CarmenReader(log, skip_bad=True)
    records = list(reader)
    assert [r.line for r in records] == [2, 4]
    assert reader.stats.bad_lines == 1 and ":3:" in reader.stats.bad_examples[0]


def test_a_truncated_last_line_is_named_as_truncated(tmp_path):
    truth = write_synthetic_log(tmp_path / "full.log", n_scans=3)
    lines = list(truth["lines"])
    flaser = max(i for i, line in enumerate(lines) if line.startswith("FLASER"))
    cut = lines[: flaser + 1]
    cut[-1] = cut[-1][: len(cut[-1]) // 2]
    log = write_lines(tmp_path / "cut.log", cut, final_newline=False)
    with pytest.raises(CarmenLogError, match=rf":{flaser + 1}: truncated line"):
        list(CarmenReader(log))
    reader = CarmenReader(log, skip_bad=True)
    assert sum(isinstance(r, FLaserRecord) for r in reader) == 2 and reader.stats.bad_lines == 1


def test_a_truncated_gzip_stream_is_an_error_naming_the_file(tmp_path):
    write_synthetic_log(tmp_path / "log.gz", n_scans=10)
    data = (tmp_path / "log.gz").read_bytes()
    (tmp_path / "cut.gz").write_bytes(data[: len(data) // 2])
    with pytest.raises(CarmenLogError, match=r"cut\.gz:\d+: compressed stream"):
        list(CarmenReader(tmp_path / "cut.gz"))
    reader = CarmenReader(tmp_path / "cut.gz", skip_bad=True)
    assert len(list(reader)) > 0 and reader.stats.bad_lines == 1


def test_a_missing_log_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nowhere\.log"):
        CarmenReader(tmp_path / "nowhere.log")


def test_out_of_order_stamps_keep_file_order_and_are_clamped(tmp_path):
    log = write_lines(
        tmp_path / "log",
        [
            "ODOM 0.0 0 0 0 0 0 1.0 h 1.0",
            "ODOM 0.1 0 0 0 0 0 2.0 h 2.0",
            "ODOM 0.2 0 0 0 0 0 1.5 h 1.5",  # 0.5 s backwards: clamped to 2.0, kept in place
            "ODOM 0.3 0 0 0 0 0 2.5 h 2.5",
        ],
    )
    reader = CarmenReader(log)
    records = list(reader)
    assert [r.pose[0] for r in records] == [0.0, 0.1, 0.2, 0.3]
    assert [r.stamp for r in records] == [1.0, 2.0, 2.0, 2.5]
    assert records[2].ipc_timestamp == 1.5
    assert reader.stats.clamped_stamps == 1 and reader.stats.max_backward_s == pytest.approx(0.5)
    increments = list(odometry_increments(records))
    assert all(i.stamp >= i.stamp_before for i in increments)
    np.testing.assert_allclose([i.pose[0] - i.pose_before[0] for i in increments], [0.1, 0.1, 0.1])


# ---------------------------------------------------------------------- conversion
def test_laser_scan_follows_carmens_beam_convention_and_maps_no_return_to_max_range(tmp_path):
    write_synthetic_log(tmp_path / "log", n_scans=2, no_return_fraction=0.2)
    record = next(r for r in CarmenReader(tmp_path / "log") if isinstance(r, FLaserRecord))
    scan = laser_scan(record, max_range=20.0)
    assert scan.angles[0] == pytest.approx(-math.pi / 2)
    assert scan.angles[-1] == pytest.approx(math.radians(89.0))
    assert scan.angles[90] == pytest.approx(0.0)
    no_return = record.ranges >= 80.0
    assert no_return.any()
    assert np.all(scan.ranges[no_return] == 20.0) and scan.range_max == 20.0
    np.testing.assert_array_equal(scan.ranges[~no_return], np.minimum(record.ranges[~no_return], 20.0))
    assert np.all(laser_scan(record, max_range=2.0).ranges <= 2.0)
    assert beam_angles(181) == (pytest.approx(-math.pi / 2), pytest.approx(math.pi / 180))


def test_increments_are_raw_odometry_and_never_carry_the_slam_correction(tmp_path):
    """The drifting raw odometry makes every anchor jump (the correction) large; the increments
    must reproduce the raw motion exactly and never end at an anchor."""
    truth = write_synthetic_log(tmp_path / "log", n_scans=15)
    records = list(CarmenReader(tmp_path / "log"))
    anchors = np.array([r.pose for r in records if isinstance(r, OdomRecord) and r.anchor])
    steps = list(scan_steps(records))
    assert len(steps) == 15 and steps[0].odometry is None
    for step, raw in zip(steps[1:], truth["raw_steps"], strict=True):
        assert step.n_increments == len(raw)
        for increment, expected in zip(step.increments, raw, strict=True):
            np.testing.assert_allclose(relative(increment.pose_before, increment.pose), expected, atol=2e-5)
            assert not np.any(np.all(np.abs(anchors - increment.pose) < 1e-9, axis=1)), "increment into an anchor"
        chained = relative(step.odometry.pose_before, step.odometry.pose)
        total = np.zeros(3)
        for delta in raw:
            total = compose(total, delta)
        np.testing.assert_allclose(chained, total, atol=1e-4)
    # The correction is real: dead-reckoned poses drift away from the corrected ones.
    gaps = [np.hypot(*(s.increments[-1].pose[:2] - s.corrected_pose[:2])) for s in steps[1:]]
    assert min(gaps) > 0.005


def test_without_bridging_only_consecutive_non_anchor_lines_make_increments(tmp_path):
    write_synthetic_log(tmp_path / "log", n_scans=6, odom_per_scan=4)
    records = list(CarmenReader(tmp_path / "log"))
    bridged = list(odometry_increments(records, bridge_anchors=True))
    strict = list(odometry_increments(records, bridge_anchors=False))
    assert len(bridged) == 5 * 4 and len(strict) == 5 * 3
    anchor_lines = {r.line for r in records if isinstance(r, OdomRecord) and r.anchor}
    assert anchor_lines and all(
        not np.array_equal(i.pose_before, r.pose) for i in strict for r in records if r.line in anchor_lines
    )


def test_chain_increments_composes_relative_motions_across_frames():
    from filters.messages import OdometryIncrement

    a = OdometryIncrement(0.0, 1.0, np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, math.pi / 2]))
    b = OdometryIncrement(1.0, 2.0, np.array([5.0, 5.0, 0.0]), np.array([6.0, 5.0, 0.0]))  # another frame
    chained = chain_increments([a, b])
    np.testing.assert_allclose(chained.pose, [1.0, 1.0, math.pi / 2], atol=1e-12)
    assert chained.stamp_before == 0.0 and chained.stamp == 2.0
    assert chain_increments([]) is None


# ---------------------------------------------------------------------- the Intel Research Lab log
@pytest.mark.slow
@needs_intel_log
def test_intel_log_counts_and_anchors():
    reader = CarmenReader(INTEL_LOG)
    records = list(reader)
    stats = reader.stats
    assert (stats.flaser, stats.odom, stats.anchors, stats.bad_lines) == (910, 14541, 910, 0)
    assert stats.skipped == {"#": 2, "PARAM": 2, "NEFF": 910}
    assert 0 < stats.max_backward_s < 1.0
    scans = [r for r in records if isinstance(r, FLaserRecord)]
    assert all(r.ranges.size == 180 for r in scans)
    assert all(np.array_equal(r.pose, r.odom_pose) for r in scans)  # the corrected log's convention
    # Every anchor repeats the pose of the scan just before it: the SLAM correction, never odometry.
    previous: FLaserRecord | None = None
    for r in records:
        if isinstance(r, OdomRecord) and r.anchor:
            assert previous is not None and np.allclose(r.pose, previous.pose, atol=1e-6)
        previous = r if isinstance(r, FLaserRecord) else None
    steps = list(scan_steps(records))
    assert len(steps) == 910 and all(s.n_increments > 0 for s in steps)
    stamps = [s.scan.stamp for s in steps]
    assert all(b >= a for a, b in itertools.pairwise(stamps))
