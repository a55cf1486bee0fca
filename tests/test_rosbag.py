"""ROS 2 bags in: CARMEN logs converted to bags (sqlite3 and MCAP storage) read back into the same
scan steps as the CARMEN reader gives, replayed to the same figures, and bags that cannot be
replayed refused with a message naming the topic. The Intel Research Lab log: a slice by
default, the whole log's figures against the CARMEN path's in the slow tests."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_carmen import INTEL_LOG, needs_intel_log, write_synthetic_log
from test_mapping import map_synthetic_log

from filters.geometry import wrap_angle
from filters.logs.carmen import CarmenReader, OdomRecord, scan_steps
from filters.logs.rosbag import BagLogError, BagTopics, is_bag, read_bag, write_carmen_bag
from filters.maps import load_map
from filters.mcl import MCLConfig
from train import convert_log, replay_log

STORAGES = ("sqlite3", "mcap")


def cli(command: str, argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="coopmcl")
    module = {"replay-log": replay_log, "convert-log": convert_log}[command]
    module.add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args([command, *argv])
    return args.run(args)


@pytest.fixture(scope="module")
def room(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("room")
    write_synthetic_log(folder / "room.log", n_scans=40)
    _, path = map_synthetic_log(folder / "room.log", folder / "room.yaml")
    return {"folder": folder, "log": folder / "room.log", "map": path}


def assert_same_steps(carmen: list, bag: list) -> None:
    """The bag's scan steps are the CARMEN reader's up to ROS's float32 ranges and quaternions."""
    assert len(bag) == len(carmen)
    for a, b in zip(carmen, bag, strict=True):
        assert b.scan.stamp == pytest.approx(a.scan.stamp, abs=1e-9)
        assert b.scan.angle_min == pytest.approx(a.scan.angle_min, abs=1e-7)
        assert b.scan.angle_increment == pytest.approx(a.scan.angle_increment, abs=1e-9)
        assert b.scan.range_max == a.scan.range_max
        np.testing.assert_allclose(b.scan.ranges, a.scan.ranges, atol=2e-6, rtol=0)
        assert b.n_increments == a.n_increments
        for x, y in zip(a.increments, b.increments, strict=True):
            np.testing.assert_allclose(y.rot_trans_rot(), x.rot_trans_rot(), atol=1e-9)
        difference = np.asarray(b.corrected_pose) - np.asarray(a.corrected_pose)
        difference[2] = wrap_angle(difference[2])
        np.testing.assert_allclose(difference, 0.0, atol=1e-9)


@pytest.mark.parametrize("storage", STORAGES)
def test_a_converted_log_reads_back_as_the_carmen_steps(room: dict[str, Path], tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    counts = write_carmen_bag(room["log"], bag, storage)
    odometry = [r for r in CarmenReader(room["log"]) if isinstance(r, OdomRecord)]
    # every raw ODOM line, and the first line when the log starts at an anchor (the frame's start)
    expected = sum(not r.anchor for r in odometry) + odometry[0].anchor
    assert counts == {"/scan": 40, "/odom": expected, "/ground_truth": 40}
    assert is_bag(bag) and not is_bag(room["log"])
    steps, stats = read_bag(bag)
    assert stats.storage == storage and stats.scans == 40 and stats.truth == 40
    assert_same_steps(list(scan_steps(CarmenReader(room["log"]))), steps)
    single = next(bag.glob("*.mcap" if storage == "mcap" else "*.db3"))
    assert is_bag(single) and len(read_bag(single)[0]) == 40  # the storage file alone reads too


def test_odometry_from_tf_reads_as_from_odom(room: dict[str, Path], tmp_path: Path) -> None:
    write_carmen_bag(room["log"], tmp_path / "tf", "mcap", BagTopics(odometry="/tf"), odometry_as_tf=True)
    steps, stats = read_bag(tmp_path / "tf", BagTopics(odometry="/tf"))
    assert stats.topics["odometry"] == "/tf (tf2_msgs/msg/TFMessage)"
    assert_same_steps(list(scan_steps(CarmenReader(room["log"]))), steps)
    with pytest.raises(BagLogError, match="/tf holds no odometry"):
        read_bag(tmp_path / "tf", BagTopics(odometry="/tf", base_frame="base_footprint"))


@pytest.mark.parametrize("storage", STORAGES)
def test_the_bag_replays_to_the_carmen_figures(room: dict[str, Path], tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    assert cli("convert-log", [str(room["log"]), str(bag), "--storage", storage]) == 0
    figures = []
    for source in (room["log"], bag):
        out = tmp_path / source.name
        argv = [str(source), "--map", str(room["map"]), "--particles", "300", "--global-starts", "2", "--window",
                "12", "--global-particles", "3000", "--timing-updates", "0", "--out", str(out)]
        assert cli("replay-log", argv) == 0
        report = json.loads((out / "replay_log.json").read_text())
        figures.append(report)
    carmen, replayed = figures
    assert replayed["reader"]["storage"] == storage
    for key in ("scans", "odometry_increments", "duration_s"):
        assert replayed["tracking"][key] == carmen["tracking"][key]
    for key in ("position_error_mean_m", "position_error_max_m", "heading_error_mean_rad"):
        assert replayed["tracking"][key] == pytest.approx(carmen["tracking"][key], abs=0.02), key
    for key in ("starts", "fraction_localized"):
        assert replayed["global_localization"][key] == carmen["global_localization"][key]


@needs_intel_log
@pytest.mark.parametrize("storage", STORAGES)
def test_a_slice_of_the_intel_log_replays_as_the_carmen_path(tmp_path: Path, storage: str) -> None:
    n = 60
    write_carmen_bag(INTEL_LOG, tmp_path / "bag", storage, max_scans=n)
    bag_steps, _ = read_bag(tmp_path / "bag")
    carmen_steps = list(scan_steps(CarmenReader(INTEL_LOG)))[:n]
    assert_same_steps(carmen_steps, bag_steps)
    grid = load_map(replay_log.DEFAULT_MAP)
    config = MCLConfig(n_particles=500, **replay_log.REAL_DATA_CONFIG)
    carmen = replay_log.track(grid, carmen_steps, config, np.random.default_rng(0))
    replayed = replay_log.track(grid, bag_steps, config, np.random.default_rng(0))
    assert replayed["position_error_mean_m"] == pytest.approx(carmen["position_error_mean_m"], abs=0.01)
    assert replayed["position_error_max_m"] < replay_log.TRACKING_TARGET_MAX


# ---------------------------------------------------------------------- bags that cannot be replayed
def _typestore() -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _header(ts: Any, t: float, frame: str = "") -> Any:
    stamp = ts.types["builtin_interfaces/msg/Time"](sec=int(t), nanosec=round((t - int(t)) * 1e9))
    return ts.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def _pose(ts: Any, x: float) -> Any:
    point = ts.types["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0)
    quaternion = ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    return ts.types["geometry_msgs/msg/Pose"](position=point, orientation=quaternion)


def _scan(ts: Any, t: float) -> Any:
    return ts.types["sensor_msgs/msg/LaserScan"](
        header=_header(ts, t, "laser"), angle_min=-1.5, angle_max=1.5, angle_increment=0.1, time_increment=0.0,
        scan_time=0.0, range_min=0.1, range_max=8.0, ranges=np.full(31, 2.0, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )


def _odometry(ts: Any, t: float, x: float) -> Any:
    zero = np.zeros(36)
    vector = ts.types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    twist = ts.types["geometry_msgs/msg/Twist"](linear=vector, angular=vector)
    return ts.types["nav_msgs/msg/Odometry"](
        header=_header(ts, t, "odom"), child_frame_id="base_link",
        pose=ts.types["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(ts, x), covariance=zero),
        twist=ts.types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=zero),
    )


def _truth(ts: Any, t: float, x: float) -> Any:
    return ts.types["geometry_msgs/msg/PoseStamped"](header=_header(ts, t, "map"), pose=_pose(ts, x))


def write_bag(path: Path, messages: list[tuple[str, float, Any]]) -> Path:
    """A bag of (topic, receive time, message), each topic typed by its first message."""
    from rosbags.rosbag2 import Writer

    ts = _typestore()
    with Writer(path, version=9) as writer:
        connections: dict[str, Any] = {}
        for topic, t, message in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, message.__msgtype__, typestore=ts)
            writer.write(connections[topic], round(t * 1e9), ts.serialize_cdr(message, message.__msgtype__))
    return path


def good_messages(ts: Any, n: int = 5) -> list[tuple[str, float, Any]]:
    out = []
    for k in range(n):
        t = 1.0 + 0.5 * k
        out += [("/odom", t, _odometry(ts, t, 0.1 * k)), ("/scan", t + 0.01, _scan(ts, t + 0.01)),
                ("/ground_truth", t + 0.01, _truth(ts, t + 0.01, 0.1 * k))]
    return out


def test_a_well_formed_bag_reads(tmp_path: Path) -> None:
    steps, stats = read_bag(write_bag(tmp_path / "ok", good_messages(_typestore())))
    assert stats.scans == 5 and stats.odometry == 5
    assert [s.n_increments for s in steps] == [0, 1, 1, 1, 1]
    assert steps[0].scan.range_max == 8.0 and steps[0].scan.ranges.size == 31
    assert steps[2].corrected_pose[0] == pytest.approx(0.2)


def test_scans_of_equal_stamps_take_their_truth_in_order(tmp_path: Path) -> None:
    ts = _typestore()
    messages = good_messages(ts, 3)
    messages += [("/scan", 3.0, _scan(ts, 2.01)), ("/ground_truth", 3.0, _truth(ts, 2.01, 7.0))]  # a clamped clock
    steps, _ = read_bag(write_bag(tmp_path / "bag", messages))
    assert [s.scan.stamp for s in steps][-2:] == pytest.approx([2.01, 2.01])
    assert [s.corrected_pose[0] for s in steps] == pytest.approx([0.0, 0.1, 0.2, 7.0])


def test_a_missing_topic_is_named(tmp_path: Path) -> None:
    messages = [m for m in good_messages(_typestore()) if m[0] != "/scan"]
    with pytest.raises(BagLogError, match=r"no topic /scan for the scan \(name it with --scan-topic\).*/odom"):
        read_bag(write_bag(tmp_path / "bag", messages))
    with pytest.raises(BagLogError, match="no topic /truth"):
        read_bag(write_bag(tmp_path / "bag2", good_messages(_typestore())), BagTopics(truth="/truth"))


def test_a_wrong_message_type_is_named(tmp_path: Path) -> None:
    ts = _typestore()
    messages = [("/scan", t, _truth(ts, t, 0.0)) if topic == "/scan" else (topic, t, m)
                for topic, t, m in good_messages(ts)]
    with pytest.raises(BagLogError, match=r"topic /scan is geometry_msgs/msg/PoseStamped.*sensor_msgs/msg/LaserScan"):
        read_bag(write_bag(tmp_path / "bag", messages))


def test_a_clock_that_goes_back_is_named(tmp_path: Path) -> None:
    ts = _typestore()
    messages = good_messages(ts)
    messages.append(("/odom", 9.0, _odometry(ts, 2.2, 1.0)))  # received last, stamped in the past
    with pytest.raises(BagLogError, match=r"topic /odom: the clock goes backwards at message 6"):
        read_bag(write_bag(tmp_path / "bag", messages))


def test_a_scan_without_truth_is_named(tmp_path: Path) -> None:
    ts = _typestore()
    messages = [m for m in good_messages(ts) if not (m[0] == "/ground_truth" and m[1] > 2.5)]
    with pytest.raises(BagLogError, match=r"topic /ground_truth: no pose within 0\.05 s of scan 4"):
        read_bag(write_bag(tmp_path / "bag", messages))


def test_replay_log_reports_a_bad_bag_and_refuses_carmen_options(room: dict[str, Path], tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", [m for m in good_messages(_typestore()) if m[0] != "/odom"])
    with pytest.raises(SystemExit, match=r"replay-log: .*no topic /odom"):
        cli("replay-log", [str(bag), "--map", str(room["map"]), "--out", str(tmp_path / "out")])
    with pytest.raises(SystemExit, match="for CARMEN logs"):
        cli("replay-log", [str(bag), "--skip-bad", "--out", str(tmp_path / "out")])
    with pytest.raises(SystemExit, match="exists already"):
        cli("convert-log", [str(room["log"]), str(bag)])


# ---------------------------------------------------------------------- the whole Intel log
def _replayed(source: Path, out: Path) -> dict:
    assert cli("replay-log", [str(source), "--timing-updates", "0", "--out", str(out)]) == 0
    return json.loads((out / "replay_log.json").read_text())


@pytest.fixture(scope="module")
def carmen_replay(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The whole CARMEN log's replay, once for both storages."""
    return _replayed(INTEL_LOG, tmp_path_factory.mktemp("carmen"))


@pytest.mark.slow
@needs_intel_log
@pytest.mark.parametrize("storage", STORAGES)
def test_the_intel_bag_replays_to_the_carmen_figures(tmp_path: Path, storage: str, carmen_replay: dict) -> None:
    """The whole log through ``replay-log``, CARMEN and bag: the same tracking and global
    localization figures within the run-to-run noise (the filter is chaotic: float32 ranges
    move its particles by far less than a millimetre, and the runs part from there)."""
    bag = tmp_path / "bag"
    assert cli("convert-log", [str(INTEL_LOG), str(bag), "--storage", storage]) == 0
    carmen, replayed = carmen_replay, _replayed(bag, tmp_path / "replayed")
    assert replayed["tracking"]["scans"] == carmen["tracking"]["scans"] == 910
    assert replayed["tracking"]["odometry_increments"] == carmen["tracking"]["odometry_increments"]
    assert replayed["tracking"]["position_error_mean_m"] == pytest.approx(
        carmen["tracking"]["position_error_mean_m"], abs=0.01
    )
    assert replayed["tracking"]["position_error_max_m"] <= replay_log.TRACKING_TARGET_MAX
    assert math.isclose(
        replayed["global_localization"]["fraction_localized"],
        carmen["global_localization"]["fraction_localized"],
        abs_tol=0.15,
    )
