"""``replay-log`` through a small argparse wrapper: a synthetic room log (fast), the Intel Research
Lab log against the tracking and global-localization targets (slow; skipped without the log)."""

from __future__ import annotations

import argparse
import json

import pytest
from test_carmen import INTEL_LOG, needs_intel_log, write_lines, write_synthetic_log
from test_mapping import map_synthetic_log

from train import replay_log


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="coopmcl")
    replay_log.add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["replay-log", *argv])
    return args.run(args)


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    folder = tmp_path_factory.mktemp("room")
    truth = write_synthetic_log(folder / "room.log.gz", n_scans=40)
    _, path = map_synthetic_log(folder / "room.log.gz", folder / "room.yaml")
    return {"folder": folder, "log": folder / "room.log.gz", "map": path, "truth": truth}


FAST = [
    "--particles",
    "300",
    "--global-starts",
    "2",
    "--window",
    "12",
    "--global-particles",
    "3000",
    "--timing-updates",
    "3",
]


def test_replay_of_a_synthetic_log_tracks_and_writes_its_plot_and_json(room, tmp_path, capsys):
    out = tmp_path / "out"
    assert run([str(room["log"]), "--map", str(room["map"]), *FAST, "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    tracking = report["tracking"]
    assert tracking["scans"] == 40 and tracking["odometry_increments"] == 39 * 4
    assert tracking["position_error_mean_m"] < 0.1 and tracking["position_error_max_m"] < 0.3
    g = report["global_localization"]
    assert g["starts"] == 2 and len(g["runs"]) == 2 and 0.0 <= g["fraction_localized"] <= 1.0
    rates = report["update_rate"]
    assert rates["n_particles"] == 300 and rates["real"]["hz"] > 0 and rates["simulated"]["hz"] > 0
    assert report["reader"]["skipped"] == {"#": 1, "PARAM": 1, "NEFF": 40}
    assert (out / "replay_log.png").stat().st_size > 20_000
    full = json.loads((out / "replay_log.json").read_text())
    assert len(full["tracking"]["series"]["position_error_m"]) == 40


def test_the_same_seed_replays_the_same_figures(room, tmp_path):
    figures = []
    for name in ("a", "b"):
        run(
            [
                str(room["log"]),
                "--map",
                str(room["map"]),
                *FAST,
                "--timing-updates",
                "0",
                "--seed",
                "3",
                "--out",
                str(tmp_path / name),
            ]
        )
        report = json.loads((tmp_path / name / "replay_log.json").read_text())
        figures.append((report["tracking"]["series"], report["global_localization"]["runs"]))
    assert figures[0] == figures[1]


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ("ODOM 1 2 3 0 0 0 5.0 h", r"replay-log: .*bad\.log:\d+: ODOM needs 10 fields"),
        ("FLASER 181 1.0 2.0 0 0 0 0 0 0 5.0 h 5.0", r"replay-log: .*bad\.log:\d+: FLASER declares 181 ranges"),
        ("ODOM 1 2 x 0 0 0 5.0 h 5.0", r"replay-log: .*bad\.log:\d+: ODOM field 3 is not a number"),
    ],
)
def test_bad_lines_end_the_job_naming_the_line_or_are_skipped_with_skip_bad(room, tmp_path, capsys, bad, match):
    lines = list(room["truth"]["lines"])
    lines.insert(30, bad)
    log = write_lines(tmp_path / "bad.log", lines)
    argv = [
        str(log),
        "--map",
        str(room["map"]),
        *FAST,
        "--timing-updates",
        "0",
        "--global-starts",
        "0",
        "--out",
        str(tmp_path / "out"),
    ]
    with pytest.raises(SystemExit, match=match + ".*") as info:
        run(argv)
    assert ":31:" in str(info.value)
    assert run([*argv, "--skip-bad", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["reader"]["bad_lines"] == 1 and ":31:" in report["reader"]["bad_examples"][0]


def test_a_map_that_is_not_the_logs_building_is_refused(room, tmp_path):
    import numpy as np

    from filters.maps import OccupancyGrid

    tiny = OccupancyGrid(np.zeros((3, 3), dtype=np.int8), 0.1, origin=(0.0, 0.0)).to_yaml(tmp_path / "tiny.yaml")
    with pytest.raises(SystemExit, match=r"--map .*tiny\.yaml: 100% of the log's true poses are off its free floor "
                                         r"\(40 outside its 0\.3 × 0\.3 m"):
        run([str(room["log"]), "--map", str(tiny), *FAST, "--out", str(tmp_path / "out")])


def test_missing_inputs_are_named(room, tmp_path):
    with pytest.raises(SystemExit, match=r"nowhere\.log"):
        run([str(tmp_path / "nowhere.log"), "--map", str(room["map"]), "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match=r"--map: .*nowhere\.yaml"):
        run([str(room["log"]), "--map", str(tmp_path / "nowhere.yaml"), "--out", str(tmp_path)])
    one_scan = write_lines(tmp_path / "one.log", [line for line in room["truth"]["lines"][:8]])
    with pytest.raises(SystemExit, match="at least 2 are needed"):
        run([str(one_scan), "--map", str(room["map"]), "--out", str(tmp_path)])
    with pytest.raises(SystemExit):
        run([str(room["log"]), "--particles", "0"])


def test_start_scans_are_spread_and_fit_their_window():
    starts = replay_log.start_scans(910, 20, 60)
    assert len(starts) == 20 and starts[0] == 0 and starts[-1] == 850
    assert replay_log.start_scans(10, 3, 60).tolist() == [0]
    assert replay_log.start_scans(910, 0, 60).size == 0


@pytest.mark.slow
@needs_intel_log
def test_intel_log_replay_meets_the_issue_targets(tmp_path):
    """The targets on the real log: tracking mean ≤ 0.10 m and never above 0.5 m; global
    localization from 20 starts ≥ 80 % within 60 scans; update rates, real next to simulated."""
    out = tmp_path / "intel"
    assert run([str(INTEL_LOG), "--out", str(out), "--timing-updates", "20"]) == 0
    report = json.loads((out / "replay_log.json").read_text())
    tracking = report["tracking"]
    assert tracking["scans"] == 910
    assert tracking["position_error_mean_m"] <= 0.10
    assert tracking["position_error_max_m"] <= 0.5
    assert tracking["heading_error_mean_rad"] < 0.05
    g = report["global_localization"]
    assert g["starts"] == 20 and g["window_scans"] == 60
    assert g["fraction_localized"] >= 0.8
    assert report["update_rate"]["n_particles"] == 2000
    assert report["update_rate"]["real"]["hz"] > 0 and report["update_rate"]["simulated"]["hz"] > 0
    assert report["reader"]["skipped"] == {"#": 2, "PARAM": 2, "NEFF": 910}
