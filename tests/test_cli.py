"""The ``coopmcl`` command line, end to end."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from train.cli import build_parser, main


def test_subcommands_are_the_built_jobs():
    parser = build_parser()
    choices = next(a for a in parser._actions if a.dest == "command").choices
    jobs = {"reproduce", "study", "evaluate", "benchmark", "train", "curves", "demo", "calibrate-points",
            "replay-log", "convert-log", "bench"}
    assert set(choices) == jobs


def test_demo_writes_its_picture_and_figures(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--time-limit", "90"]) == 0
    summary = json.loads((tmp_path / "demo.json").read_text())
    assert summary["reached_goal"] and summary["collisions"] == 0
    assert summary["frames_with_robot_in_view"]["cam1"] > 10
    assert 0.0 < summary["odometry_drift_m"] < 1.0
    for name in summary["files"]:
        assert (tmp_path / name).stat().st_size > 10_000
    assert json.loads(capsys.readouterr().out)["scenario"] == "office"


def test_demo_refuses_an_unwritable_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit, match="cannot write"):
        main(["demo", "--out", str(blocker / "sub")])


def test_demo_names_an_unknown_map():
    with pytest.raises(FileNotFoundError, match=r"nowhere\.yaml"):
        main(["demo", "--map", "nowhere.yaml"])


def test_calibrate_points_through_the_main_command(capsys):
    code = main(["calibrate-points", "tests/data/tsai_synthetic_cd.txt", "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) == {"f", "kappa1", "Tx", "Ty", "Tz", "Rx", "Ry", "Rz", "Cx", "Cy", "rms_px", "mean_px", "max_px"}


def test_console_script_runs_in_a_fresh_process():
    out = subprocess.run([sys.executable, "-m", "train.cli", "--help"], capture_output=True, text=True, check=True)
    assert "demo" in out.stdout and "bench" in out.stdout
