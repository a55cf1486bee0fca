"""``coopmcl reproduce``: the paper's experiments end to end (small), and its bad input."""

from __future__ import annotations

import json
import math

import pytest

from train.cli import main
from train.experiments import CONFIGURATIONS, run_once
from train.reproduce import REPORT_TIMES


@pytest.mark.slow
def test_reproduce_two_runs_writes_valid_results_and_plots(tmp_path, capsys):
    code = main(["reproduce", "--runs", "2", "--out", str(tmp_path)])
    assert code == 0
    results = json.loads((tmp_path / "results.json").read_text())  # strict JSON: no Infinity
    assert set(results["configurations"]) == set(CONFIGURATIONS)
    for entry in results["configurations"].values():
        assert entry["runs"] == 2
        for t in REPORT_TIMES:
            interval = entry[f"error_at_{t:g}s"]
            assert interval["low"] <= interval["estimate"] <= interval["high"]
            assert 0.0 <= interval["estimate"] < 40.0
    assert set(results["cameras"]) == {"cam1", "cam2"}
    for name in ("figure10.png", "beliefs.png"):
        assert (tmp_path / name).stat().st_size > 5_000
    assert "| + positive and negative (4.2) | 2 |" in (tmp_path / "results.md").read_text()
    assert len((tmp_path / "runs.jsonl").read_text().splitlines()) == 8
    assert "| configuration |" in capsys.readouterr().out


def test_a_run_records_once_a_second_and_detects_at_b():
    result = run_once("positive", seed=3, duration_s=20.0, camera_mode="geometric")
    assert result.times == pytest.approx([float(t) for t in range(21)])
    assert all(math.isfinite(e) and e >= 0 for e in result.sample_error)
    # the robot reaches camera 1's view about 15 s after A; a stray false detection may come earlier
    assert result.positive_updates == len(result.detection_times) > 10 and result.negative_updates == 0
    in_view = [t for t in result.detection_times if 14.0 < t <= 20.0]
    assert len(in_view) >= 0.9 * len(result.detection_times)
    assert min(in_view) < 17.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--runs", "0"], "--runs must be >= 1"),
        (["--jobs", "0"], "--jobs must be >= 1"),
        (["--duration", "10"], "--duration must be at least 30"),
        (["--configurations", "laser-only,telepathy"], "unknown ['telepathy']"),
    ],
)
def test_bad_arguments(argv, message):
    with pytest.raises(SystemExit, match=__import__("re").escape(message)):
        main(["reproduce", *argv])


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit, match="cannot write"):
        main(["reproduce", "--out", str(blocker / "results")])
