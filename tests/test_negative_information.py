"""``coopmcl study negative-information``: its statistics on known samples, a tiny grid end to
end, its camera layouts, and its bad arguments."""

from __future__ import annotations

import itertools
import json
import math
import re

import numpy as np
import pytest

from coopmcl_env.calibration_runs import exact_camera_models
from coopmcl_env.world.appearance import DEFAULT_ROBOT
from coopmcl_env.world.office import OFFICE_SCENARIO_PATH
from coopmcl_env.world.paper_corridor import corridor_scenario_path
from coopmcl_env.world.scenario import add_cameras, is_drivable, load_scenario
from coopmcl_env.world.visibility import visible_floor_mask
from train.cli import main
from train.negative_information import (
    LOST_BEYOND_M,
    coverage,
    lost_share,
    paper_cell,
    prepare_layouts,
    summarise_cell,
)
from train.statistics import paired_ratio_of_means, restricted_times, time_to_stay_below


# ---------------------------------------------------------------- statistics on known samples
def test_ratio_of_paired_means_is_exact_when_every_pair_has_the_same_ratio():
    positive = np.array([4.0, 9.0, 16.0, 40.0, 2.0])
    interval = paired_ratio_of_means(0.5 * positive, positive, seed=1)
    assert interval.estimate == pytest.approx(0.5)
    assert interval.low == pytest.approx(0.5) and interval.high == pytest.approx(0.5)
    assert interval.n == 5


def test_ratio_interval_is_paired_and_reproducible():
    rng = np.random.default_rng(0)
    positive = rng.uniform(1.0, 40.0, size=30)  # spread widely across seeds …
    negative = 0.8 * positive + rng.normal(0.0, 0.1, size=30)  # … but each pair keeps its ratio
    interval = paired_ratio_of_means(negative, positive, seed=7)
    assert interval.estimate == pytest.approx(negative.mean() / positive.mean())
    assert interval.low <= interval.estimate <= interval.high
    assert interval.low > 0.78 and interval.high < 0.82  # unpaired, the spread would make it far wider
    assert paired_ratio_of_means(negative, positive, seed=7) == interval
    shuffled = paired_ratio_of_means(rng.permutation(negative), positive, seed=7)
    assert shuffled.high - shuffled.low > 5 * (interval.high - interval.low)


def test_ratio_of_means_edge_cases():
    ratio = paired_ratio_of_means([1.0, 2.0], [0.0, 0.0])
    assert math.isnan(ratio.estimate) and ratio.high == math.inf
    with pytest.raises(ValueError, match="pair up"):
        paired_ratio_of_means([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="restrict the times first"):
        paired_ratio_of_means([1.0, math.inf], [1.0, 2.0])


def test_restricted_times_count_failures_at_the_limit():
    assert restricted_times([3.0, math.inf, 50.0, 0.0], 40.0).tolist() == [3.0, 40.0, 40.0, 0.0]
    with pytest.raises(ValueError, match="limit"):
        restricted_times([1.0], 0.0)


def test_time_to_stay_below():
    times = [0.0, 1.0, 2.0, 3.0, 4.0]
    assert time_to_stay_below(times, [5.0, 0.4, 0.6, 0.3, 0.2], 0.5) == 3.0  # dipped at 1 s, stayed from 3 s
    assert time_to_stay_below(times, [5.0, 0.4, 0.3, 0.2, 0.6], 0.5) == math.inf  # above at the end
    assert time_to_stay_below(times, [0.1] * 5, 0.5) == 0.0
    assert time_to_stay_below(times, [5.0, 5.0, 0.5, 0.4, 0.4], 0.5) == 3.0  # 0.5 is not below 0.5


def test_lost_share_counts_runs_beyond_the_radius():
    assert LOST_BEYOND_M == 0.5
    assert lost_share([0.1, 0.7, None, 0.5, 2.0]) == pytest.approx(0.5)  # 0.7 and 2.0 of four
    assert lost_share([None, None]) is None
    assert lost_share([0.2, 0.3]) == 0.0


def _fake_run(mode: str, seed: int, settle_at: float, nearest_first: float | None, duration: float = 40.0) -> dict:
    times = [float(t) for t in range(int(duration) + 1)]
    return {
        "mode": mode,
        "seed": seed,
        "times": times,
        "sample_error": [3.0 if t < settle_at else 0.05 for t in times],
        "nearest_particle_m": [1.0 if t < 5 else 0.1 for t in times],
        "first_negative_s": 0.1 if nearest_first is not None else None,
        "nearest_at_first_negative_m": nearest_first,
        "first_detection_s": 15.0,
    }


def test_a_cell_on_known_runs():
    runs = []
    for seed, (p_settle, pn_settle, nearest) in enumerate(
        [(20.0, 10.0, 0.1), (20.0, 10.0, 0.9), (30.0, 15.0, 0.2), (math.inf, math.inf, 0.3)]
    ):
        runs.append(_fake_run("positive", seed, p_settle, None))
        runs.append(_fake_run("positive-negative", seed, pn_settle, nearest))
    runs.append(_fake_run("positive", 9, 1.0, None))  # a seed without its pair is left out
    cell = summarise_cell(runs, duration_s=40.0)
    assert cell["runs"] == 4
    p, pn = cell["positive"], cell["positive_negative"]
    # never settling counts at the 40 s limit: (20 + 20 + 30 + 40) / 4 and (10 + 10 + 15 + 40) / 4
    assert p["restricted_mean_s"]["estimate"] == pytest.approx(27.5)
    assert pn["restricted_mean_s"]["estimate"] == pytest.approx(18.75)
    assert cell["gain"]["estimate"] == pytest.approx(18.75 / 27.5)
    assert cell["gain"]["low"] <= cell["gain"]["estimate"] <= cell["gain"]["high"] < 1.0
    assert cell["difference_s"]["estimate"] == pytest.approx(18.75 - 27.5)
    assert p["error_at_10s"]["estimate"] == pytest.approx(3.0)
    assert pn["error_at_10s"]["estimate"] == pytest.approx((0.05 + 0.05 + 3.0 + 3.0) / 4)
    assert p["localized_share"] == pytest.approx(0.75)
    assert cell["true_pose_lost_share"] == pytest.approx(0.25)  # only seed 1's nearest particle was beyond 0.5 m
    assert pn["true_pose_lost_share_at"] == {"5s": 0.0, "10s": 0.0}
    assert summarise_cell([_fake_run("positive", 0, 1.0, None)], 40.0) is None


def test_the_paper_cell_is_the_nearest_one():
    cells = [{"floor": f, "particles": n, "cameras": k} for f in ("office", "paper-corridor")
             for n in (400, 1000) for k in (2, 3)]
    assert paper_cell(cells) == {"floor": "paper-corridor", "particles": 400, "cameras": 2}
    assert paper_cell([c for c in cells if c["floor"] == "office"])["particles"] == 400
    assert paper_cell([]) is None


# ---------------------------------------------------------------- floors, layouts, camera models
def test_paper_corridor_is_half_turn_symmetric_and_meets_camera_1_on_the_way_to_b(tmp_path):
    scenario = load_scenario(corridor_scenario_path(tmp_path))
    grid = scenario.grid
    assert np.array_equal(grid.free, grid.free[::-1, ::-1])  # the laser alone cannot tell the ends apart
    route = scenario.path_points("paper")
    assert is_drivable(grid, route)
    marker = visible_floor_mask(scenario.camera("cam1"), grid, DEFAULT_ROBOT.marker_height)
    a, b = route[0], route[1]
    along = a + np.linspace(0.0, 1.0, 400)[:, None] * (b - a)
    rc = grid.world_to_cell(along)
    first_seen = along[np.argmax(marker[rc[:, 0], rc[:, 1]])]
    assert 4.0 < float(np.hypot(*(first_seen - a))) < 5.0  # 13-17 s at 0.3 m/s
    assert 0.4 < coverage(scenario)[0] < 0.7


def test_added_cameras_watch_new_floor_and_keep_the_scenarios_own(tmp_path):
    own = load_scenario(OFFICE_SCENARIO_PATH)
    more = add_cameras(own, 4, seed=0)
    assert more.cameras[:2] == own.cameras and more.places == own.places and more.paths == own.paths
    assert [m.id for m in more.cameras] == ["cam1", "cam2", "cam3", "cam4"]
    views = [visible_floor_mask(m.camera(), own.grid) for m in more.cameras]
    watched_before = views[0] | views[1]
    assert not np.any(views[2] & watched_before) and not np.any(views[3] & (watched_before | views[2]))
    assert add_cameras(own, 2) is own
    assert add_cameras(own, 4, seed=0) == more  # drawn from the seed


def test_exact_camera_models_project_like_the_true_cameras():
    scenario = load_scenario(OFFICE_SCENARIO_PATH)
    models = exact_camera_models(scenario)
    h = DEFAULT_ROBOT.marker_height
    for mount in scenario.cameras:
        model, true = models[mount.id], mount.camera()
        xy = scenario.grid.cell_to_world(np.argwhere(model.visible_region)[::50])
        assert np.allclose(model.world_to_pixel(xy), true.project(np.c_[xy, np.full(len(xy), h)]), atol=1e-6)
        assert model.detection_sigma == (0.05, 0.05) and model.detection_probability == 0.95


def test_layouts_are_nested_and_a_full_floor_is_run_once(tmp_path):
    layouts, notes = prepare_layouts(["paper-corridor"], [2, 4, 8], tmp_path)
    counts = [layout.cameras for layout in layouts]
    assert counts[0] == 2 and len(counts) == len(set(counts)) and counts == sorted(counts)
    assert all(0.0 < a.coverage < b.coverage <= 1.0 for a, b in itertools.pairwise(layouts))
    assert all((tmp_path / f"paper-corridor-{k}cams.scenario.yaml").is_file() for k in counts)
    if counts[-1] < 8:
        assert any("not 8" in note for note in notes)


# ---------------------------------------------------------------- end to end
def test_tiny_grid_end_to_end(tmp_path, capsys):
    target = tmp_path / "figures" / "study.json"
    argv = ["study", "negative-information", "--quick", "--floors", "paper-corridor", "--cameras", "2",
            "--jobs", "1", "--out", str(tmp_path), "--json", str(target)]
    assert main(argv) == 0
    document = json.loads(target.read_text())  # strict JSON: no Infinity
    assert document == json.loads((tmp_path / "study.json").read_text())
    assert len(document["cells"]) == 1
    cell = document["cells"][0]
    assert {"floor", "particles", "cameras", "coverage", "runs", "positive", "positive_negative", "gain",
            "true_pose_lost_share"} <= set(cell)
    assert (cell["floor"], cell["particles"], cell["cameras"], cell["runs"]) == ("paper-corridor", 100, 2, 2)
    assert 0.0 < cell["coverage"] < 1.0
    for mode in ("positive", "positive_negative"):
        for key in ("error_at_10s", "restricted_mean_s"):
            assert set(cell[mode][key]) == {"estimate", "low", "high"}
            assert cell[mode][key]["estimate"] >= 0.0
    assert set(cell["gain"]) == {"estimate", "low", "high"}
    assert cell["true_pose_lost_share"] is None or 0.0 <= cell["true_pose_lost_share"] <= 1.0
    lines = [json.loads(line) for line in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert len(lines) == 4
    assert sorted((r["mode"], r["seed"]) for r in lines) == [
        ("positive", 0), ("positive", 1), ("positive-negative", 0), ("positive-negative", 1)]
    for r in lines:
        assert len(r["times"]) == len(r["sample_error"]) == len(r["nearest_particle_m"]) == 21
        assert (r["first_negative_s"] is None) == (r["mode"] == "positive")
    for name in ("gain.png", "figure10.png", "floors.png"):
        assert (tmp_path / name).stat().st_size > 5_000
    assert "| paper-corridor | 100 | 2 |" in (tmp_path / "study.md").read_text()
    assert "| paper-corridor | 100 | 2 |" in capsys.readouterr().out


@pytest.mark.slow
def test_quick_grid_in_two_processes(tmp_path):
    assert main(["study", "negative-information", "--quick", "--out", str(tmp_path)]) == 0
    document = json.loads((tmp_path / "study.json").read_text())
    assert {c["floor"] for c in document["cells"]} == {"paper-corridor", "office"}
    planned = document["runs_planned"]
    assert planned == document["runs_finished"] == len((tmp_path / "runs.jsonl").read_text().splitlines())


# ---------------------------------------------------------------- bad arguments
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--floors", "office,atlantis"], "--floors: unknown floor 'atlantis'"),
        (["--particles", "400,0"], "--particles: every count must be >= 1, got 0"),
        (["--particles", "many"], "--particles: 'many' is not a whole number"),
        (["--cameras", "-2"], "--cameras: every count must be >= 1, got -2"),
        (["--runs", "1"], "--runs must be >= 2 (a paired interval needs two pairs), got 1"),
        (["--duration", "10"], "--duration must be at least 20 s"),
        (["--jobs", "0"], "--jobs must be >= 1"),
    ],
)
def test_bad_arguments(argv, message, tmp_path):
    with pytest.raises(SystemExit, match=re.escape(message)):
        main(["study", "negative-information", "--out", str(tmp_path), *argv])
    assert not (tmp_path / "runs.jsonl").exists()  # refused before any work


def test_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit, match="cannot write"):
        main(["study", "negative-information", "--quick", "--out", str(blocker / "results")])
