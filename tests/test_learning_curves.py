"""``coopmcl curves``: learning curves read back from a run's held-out evaluations."""

from __future__ import annotations

import json

import numpy as np
import pytest

from train.cli import main
from train.learning_curves import load_curve


def _run(tmp_path, with_times: bool = True):
    run = tmp_path / "run"
    (run / "eval").mkdir(parents=True)
    successes = np.array([[1, 0, 0, 0], [1, 1, 0, 1], [1, 1, 1, 1]], dtype=bool)
    times = np.where(successes, [[3.0, 8.0, 5.0, 2.0]], 60.0)
    np.savez(run / "eval" / "evaluations.npz", timesteps=[100, 200, 300], results=np.zeros((3, 4)),
             ep_lengths=np.ones((3, 4)), successes=successes)
    if with_times:
        np.savez(run / "eval" / "episode_times.npz", timesteps=[100, 200, 300], times=times, successes=successes)
    return run


def test_the_curve_is_the_held_out_success_and_restricted_mean(tmp_path):
    curve = load_curve(_run(tmp_path), "mine")
    assert curve.label == "mine" and curve.decisions == [100, 200, 300] and curve.episodes == 4
    assert curve.success == [0.25, 0.75, 1.0] and curve.rise == pytest.approx(0.75)
    assert curve.restricted_mean_s == pytest.approx([(3 + 180) / 4, (3 + 8 + 60 + 2) / 4, (3 + 8 + 5 + 2) / 4])
    for low, mean, high in zip(curve.restricted_low, curve.restricted_mean_s, curve.restricted_high, strict=True):
        assert low < mean < high
    # Wilson: inside [0, 1] and around the share, also at 100 %
    assert all(lo <= s <= hi for lo, s, hi in zip(curve.success_low, curve.success, curve.success_high, strict=True))
    assert curve.success_high[-1] == pytest.approx(1.0) and curve.success_low[-1] < 1.0


def test_a_run_without_end_times_has_the_success_curve_only(tmp_path):
    curve = load_curve(_run(tmp_path, with_times=False))
    assert curve.success == [0.25, 0.75, 1.0] and curve.restricted_mean_s is None


def test_the_command_writes_the_png_and_json(tmp_path, capsys):
    run = _run(tmp_path)
    out, js = tmp_path / "curves.png", tmp_path / "curves.json"
    assert main(["curves", f"{run}=goal", "--out", str(out), "--json", str(js)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    record = json.loads(js.read_text())
    assert record[0]["label"] == "goal" and record[0]["rise"] == pytest.approx(0.75)
    assert "rise from the first evaluation: +75.0 points" in capsys.readouterr().out


def test_a_folder_without_evaluations_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"eval/evaluations\.npz: no held-out evaluations"):
        load_curve(tmp_path)
