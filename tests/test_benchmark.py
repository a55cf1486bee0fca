"""``coopmcl benchmark``: the gap and the best scripted agent on known numbers, the figures of
hand-made episodes, the shipped suite, a tiny suite end to end, and bad arguments."""

from __future__ import annotations

import argparse
import json
import math

import pytest

from train import benchmark


# ---------------------------------------------------------------------- the gap
def test_gap_closed_on_known_numbers():
    assert benchmark.gap_closed(20.0, 20.0, 10.0) == 0.0  # the best scripted agent itself
    assert benchmark.gap_closed(20.0, 10.0, 10.0) == 1.0  # as fast as the oracle
    assert benchmark.gap_closed(20.0, 16.0, 10.0) == pytest.approx(0.4)
    assert benchmark.gap_closed(20.0, 25.0, 10.0) == pytest.approx(-0.5)  # slower than the best scripted
    assert benchmark.gap_closed(20.0, 5.0, 10.0) == pytest.approx(1.5)  # faster than the oracle
    assert benchmark.gap_closed(10.0, 9.0, 10.0) is None  # no gap to close
    assert benchmark.gap_closed(10.0, 9.0, 12.0) is None


def test_best_scripted_is_neither_privileged_nor_learned():
    means = {"lookahead": 12.1, "path-follower": 10.5, "random-walk": 31.0, "oracle-lookahead": 8.9, "ppo": 9.5}
    assert benchmark.best_scripted(means) == "path-follower"
    assert benchmark.best_scripted({"lookahead": 3.0, "entropy-greedy": 3.0}) == "entropy-greedy"  # a tie: by name
    assert benchmark.best_scripted({"oracle-lookahead": 1.0, "ppo-skills": 2.0}) is None
    assert [benchmark.policy_kind(p) for p in ("lookahead", "oracle-lookahead", "ppo-skills")] == [
        "scripted",
        "privileged",
        "learned",
    ]


def _record(policy: str, seed: int, draw: int, t: float | None, limit: float = 60.0) -> dict:
    return {
        "policy": policy,
        "env": "CoopMCL-Localize-v0",
        "floor": "office",
        "seed": seed,
        "draw": draw,
        "success": t is not None,
        "time_s": limit if t is None else t,
        "time_to_success_s": math.inf if t is None else t,
        "time_limit_s": limit,
        "collisions": 0,
    }


def test_floor_figures_average_the_draws_of_each_start():
    # times per (start, draw 1, draw 2): lookahead 10/20, 30/None (60); path-follower 12/12, 20/20;
    # oracle 6/8, 10/12; ppo 8/8, 15/15
    table = {
        "lookahead": [(10.0, 20.0), (30.0, None)],
        "path-follower": [(12.0, 12.0), (20.0, 20.0)],
        "oracle-lookahead": [(6.0, 8.0), (10.0, 12.0)],
        "ppo": [(8.0, 8.0), (15.0, 15.0)],
    }
    records = [
        _record(policy, seed, draw, t)
        for policy, starts in table.items()
        for seed, pair in enumerate(starts)
        for draw, t in zip((1, 2), pair, strict=True)
    ]
    floor = benchmark.floor_figures(records, draws=2, oracle="oracle-lookahead")
    figures = floor["policies"]
    # restricted means over the starts: lookahead (15 + 45) / 2, path-follower 16, oracle 9, ppo 11.5
    assert figures["lookahead"]["restricted_mean_s"]["estimate"] == pytest.approx(30.0)
    assert figures["path-follower"]["restricted_mean_s"]["estimate"] == pytest.approx(16.0)
    assert figures["lookahead"]["restricted_mean_s"]["n"] == 2  # the unit is the start, not the episode
    assert floor["best_scripted"] == "path-follower"
    assert floor["oracle_gap_s"] == pytest.approx(7.0)
    assert floor["oracle_gap_share"] == pytest.approx(7.0 / 16.0)
    assert figures["ppo"]["gap_closed"] == pytest.approx((16.0 - 11.5) / 7.0)
    assert figures["path-follower"]["gap_closed"] == 0.0 and figures["oracle-lookahead"]["gap_closed"] == 1.0
    assert figures["lookahead"]["success"] == pytest.approx(0.75) and figures["lookahead"]["episodes"] == 4
    assert math.isfinite(figures["lookahead"]["median_s"])  # 10, 20, 30, ∞: the median is 25
    assert figures["lookahead"]["median_s"] == pytest.approx(25.0)
    # start by start against path-follower: lookahead 15 - 12 and 45 - 20; the sign test's counts
    paired = figures["lookahead"]["versus_best_scripted"]
    assert paired["restricted_mean_difference_s"]["estimate"] == pytest.approx(14.0)
    assert (paired["faster"], paired["slower"], paired["ties"], paired["starts"]) == (0, 2, 0, 2)
    assert figures["ppo"]["kind"] == "learned" and figures["oracle-lookahead"]["kind"] == "privileged"


def test_a_start_missing_a_draw_is_left_out_of_the_mean():
    records = [_record("lookahead", 0, 1, 4.0), _record("lookahead", 0, 2, 6.0), _record("lookahead", 1, 1, 50.0)]
    entry = benchmark.floor_figures(records, draws=2, oracle="oracle-lookahead")["policies"]["lookahead"]
    assert entry["starts"] == 1 and entry["restricted_mean_s"]["estimate"] == pytest.approx(5.0)
    assert entry["gap_closed"] is None  # no oracle ran


# ---------------------------------------------------------------------- the suite
def test_the_shipped_suite():
    suite = benchmark.load_suite()
    assert suite.version >= 1 and len(suite.filter_draws) == 2
    assert {"office", "office-depth", "willow-garage"} <= set(suite.floors)
    assert suite.floors["office"].env == "CoopMCL-Localize-v0" and suite.floors["office"].seeds == (0, 399)
    assert suite.floors["office-depth"].env == "CoopMCL-Localize-Depth-v0"
    willow = suite.floors["willow-garage"]
    assert willow.env == "CoopMCL-Localize-LaserOnly-v0" and willow.config == {"map": "willow-garage-office"}
    rule = suite.selection
    generated = [f for f in suite.floors.values() if str(f.config.get("map", "")).startswith(rule.map_prefix)]
    assert [f.config["map"] for f in generated] == list(rule.chosen) and len(rule.chosen) == rule.count
    assert all(f.env == rule.env and f.seeds == rule.benchmark_seeds for f in generated)
    for name in ("lookahead", "path-follower", "entropy-greedy", "random-walk", suite.oracle):
        assert name in suite.policies
    assert suite.oracle == "oracle-lookahead"


def test_a_suite_whose_selection_seeds_meet_a_floors_is_refused(tmp_path):
    text = benchmark.DEFAULT_SUITE.read_text().replace("selection_seeds: [10000, 10029]", "selection_seeds: [390, 420]")
    path = tmp_path / "suite.yml"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"selection seeds \[390, 420\] overlap floor 'office'"):
        benchmark.load_suite(path)
    path.write_text(text.replace("env: CoopMCL-Localize-v0", "env: CoopMCL-Nope-v0"))
    with pytest.raises(ValueError, match="unknown env 'CoopMCL-Nope-v0'"):
        benchmark.load_suite(path)


def test_the_tasks_run_every_draw_of_every_start_with_its_own_filter_seed():
    suite = benchmark.load_suite()
    tasks = benchmark.benchmark_tasks(suite, ["office", "willow-garage"], ["lookahead", "ppo"], 3, {"time_limit": 5.0})
    assert len(tasks) == 2 * 3 * 2 * 2
    seen = {(floor, episode[0], episode[2], draw) for floor, draw, episode in tasks}
    assert len(seen) == len(tasks)
    floor, draw, (policy, env, seed, config, options) = tasks[-1]
    assert (policy, options) == ("ppo", None)
    assert (floor, env, seed) == ("willow-garage", "CoopMCL-Localize-LaserOnly-v0", 2)
    assert config == {"map": "willow-garage-office", "time_limit": 5.0, "filter_seed": draw}
    assert tasks[0][2][2] == 0 and tasks[8][2][2] == 1  # start by start across the floors


# ---------------------------------------------------------------------- the job
def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    benchmark.add_parser(parser.add_subparsers())
    return parser.parse_args(["benchmark", *argv])


def test_a_tiny_suite_end_to_end(tmp_path, capsys):
    out = tmp_path / "bench.json"
    config = json.dumps({"time_limit": 3.0, "particles": 200})
    argv = ["--floors", "office,office-depth", "--episodes", "2", "--policy", "random-walk,oracle-lookahead"]
    code = benchmark.run(_args(*argv, "--config", config, "--json", str(out)))
    assert code == 0
    report = json.loads(out.read_text())
    assert report["version"] == benchmark.load_suite().version and not report["protocol"]
    assert report["episodes_finished"] == report["episodes_planned"] == 2 * 2 * 2 * 2
    assert set(report["floors"]) == {"office", "office-depth"}
    for floor in report["floors"].values():
        assert floor["seeds"] == [0, 1] and floor["best_scripted"] == "random-walk"
        assert set(floor) >= {"env", "seeds", "policies", "best_scripted", "oracle_gap_s"}
        assert set(floor["policies"]) == {"random-walk", "oracle-lookahead"}
        for entry in floor["policies"].values():
            assert set(entry) >= {"success", "median_s", "restricted_mean_s", "gap_closed", "versus_best_scripted"}
            assert set(entry["restricted_mean_s"]) >= {"estimate", "low", "high"}
            assert entry["episodes"] == 4 and entry["starts"] == 2
    lines = (tmp_path / "bench.json.episodes.jsonl").read_text().splitlines()
    episodes = [json.loads(line) for line in lines]
    keys = {(e["floor"], e["policy"], e["seed"], e["draw"]) for e in episodes}
    assert len(keys) == len(episodes) == 16
    assert {e["draw"] for e in episodes} == set(benchmark.load_suite().filter_draws)
    printed = capsys.readouterr().out
    assert "office-depth (CoopMCL-Localize-Depth-v0, seeds 0-1)" in printed and "best scripted: random-walk" in printed


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--floors", "office,attic"], r"--floors: unknown \['attic'\]; choose from office, office-depth"),
        (["--policy", "lookahead,nope"], r"--policy: unknown \['nope'\]; choose from .*path-follower"),
        (["--policy", "+nope"], r"--policy: unknown \['nope'\]"),
        (["--policy", "lookahead,+ppo"], r"either list the policies or add to the suite's with \+name"),
        (["--episodes", "0"], r"--episodes must be >= 1, got 0"),
        (["--jobs", "0"], r"--jobs must be >= 1"),
        (["--config", '{"partcles": 10}'], r"--config for floor 'office'.*did you mean 'particles'"),
        (["--policy", "lookahead", "--ppo-model", "m.zip"], r"--ppo-model is for one learned policy"),
        (["--suite", "nowhere.yml"], r"--suite: suite nowhere\.yml: cannot read"),
    ],
)
def test_bad_arguments_are_clear_errors(argv, message, tmp_path):
    with pytest.raises(SystemExit, match=message):
        benchmark.run(_args(*argv, "--log", str(tmp_path / "log.jsonl")))


def test_the_policies_default_to_the_suites_and_plus_adds_to_them(tmp_path):
    suite = benchmark.load_suite()
    assert benchmark.parse_request(_args()).policies == list(suite.policies)
    assert benchmark.parse_request(_args("--policy", "+ppo")).policies == [*suite.policies, "ppo"]
    assert benchmark.parse_request(_args("--policy", "ppo,lookahead")).policies == ["ppo", "lookahead"]


def test_ctrl_c_keeps_the_finished_episodes_in_the_log_and_the_report(monkeypatch, tmp_path):
    calls = {"n": 0}

    def fake(task):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        floor, draw, (policy, _env, seed, _config, _options) = task
        return {**_record(policy, seed, draw, 2.0), "floor": floor}

    monkeypatch.setattr(benchmark, "_benchmark_task", fake)
    log = tmp_path / "log.jsonl"
    args = _args("--floors", "office", "--episodes", "3", "--policy", "lookahead,oracle-lookahead", "--log", str(log))
    report = benchmark.benchmark(benchmark.parse_request(args), jobs=1, log_path=log)
    assert report["interrupted"] and report["episodes_finished"] == 3 and report["episodes_planned"] == 12
    assert len(log.read_text().splitlines()) == 3
    # finished: start 0's two draws of the look-ahead and one of the oracle's (a start counts with both)
    assert report["floors"]["office"]["policies"]["lookahead"]["starts"] == 1
    assert report["floors"]["office"]["policies"]["oracle-lookahead"]["starts"] == 0
