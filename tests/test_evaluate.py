"""``coopmcl evaluate``: its statistics on hand-made episode records, an end-to-end run, bad input."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from train import evaluate


def _record(policy: str, seed: int, t: float | None, collisions: int = 0, error: float = 0.1) -> dict:
    end = 60.0 if t is None else t
    times = [float(k) for k in range(int(end) + 1)]
    return {
        "policy": policy,
        "env": "CoopMCL-Localize-v0",
        "seed": seed,
        "success": t is not None,
        "terminated": t is not None,
        "time_s": end,
        "time_to_success_s": math.inf if t is None else t,
        "time_limit_s": 60.0,
        "final_pose_error_m": error,
        "final_heading_error_deg": 1.0,
        "final_sample_error_m": error,
        "collisions": collisions,
        "wall_collisions": collisions,
        "person_collisions": 0,
        "steps": int(end * 10),
        "times": times,
        "sample_error": [max(5.0 - k, 0.2) for k in range(len(times))],
        "wall_s": 1.0,
    }


def test_summary_statistics_on_known_records():
    # 10 episodes: 7 successes at 1..7 s, 3 censored (never localized, ∞).
    records = [_record("a", s, float(s + 1)) for s in range(7)] + [_record("a", s, None) for s in range(7, 10)]
    entry = evaluate.summarise(records)["a @ CoopMCL-Localize-v0"]
    assert entry["episodes"] == 10
    assert entry["success_rate"]["estimate"] == pytest.approx(0.7)
    # Wilson 95 % interval of 7/10: [0.3968, 0.8922]
    assert entry["success_rate"]["low"] == pytest.approx(0.3968, abs=1e-3)
    assert entry["success_rate"]["high"] == pytest.approx(0.8922, abs=1e-3)
    # sorted times 1..7, ∞, ∞, ∞: median (5 + 6) / 2; for n = 10 the 95 % interval is [x(1), x(8)] (0-based 1, 8)
    tl = entry["time_to_success_s"]
    assert tl["estimate"] == pytest.approx(5.5)
    assert tl["low"] == 2.0 and math.isinf(tl["high"])
    # quartiles as order statistics: the 3rd value (ceil(2.5)) and the 8th (ceil(7.5)), censored
    q25, q75 = entry["time_to_success_quartiles_s"]
    assert q25 == 3.0 and math.isinf(q75)
    assert entry["final_pose_error_m"]["estimate"] == pytest.approx(0.1)
    # restricted mean: the failures count at the 60 s limit, (1 + … + 7 + 3·60) / 10, t interval
    capped = np.array([1, 2, 3, 4, 5, 6, 7, 60, 60, 60], dtype=float)
    rm = entry["time_to_success_restricted_mean_s"]
    assert rm["estimate"] == pytest.approx(20.8)
    half = 2.2621571627 * capped.std(ddof=1) / math.sqrt(10)  # t(0.975, 9 d.f.)
    assert (rm["low"], rm["high"]) == (pytest.approx(20.8 - half, rel=1e-6), pytest.approx(20.8 + half, rel=1e-6))


def test_the_restricted_mean_counts_a_failure_at_the_time_limit_not_where_it_ended():
    lost_early = {**_record("d", 0, None), "time_s": 12.0, "time_limit_s": 450.0}  # e.g. lost, terminated
    entry = evaluate.summarise([lost_early, _record("d", 1, 50.0)])["d @ CoopMCL-Localize-v0"]
    assert entry["time_to_success_restricted_mean_s"]["estimate"] == pytest.approx((450.0 + 50.0) / 2)
    legacy = {k: v for k, v in _record("d", 2, None).items() if k != "time_limit_s"}  # older JSONL
    assert evaluate.capped_time(legacy) == 60.0


def test_paired_comparison_counts_seed_by_seed():
    # a: 1..10 s; b: 1 s slower on seeds 0-6, tied on 7, faster on 8, both censored on 9
    a = [_record("a", s, float(s + 1)) for s in range(9)] + [_record("a", 9, None)]
    b = [_record("b", s, float(s + 2)) for s in range(7)] + [_record("b", 7, 8.0), _record("b", 8, 1.0)]
    b.append(_record("b", 9, None))
    (c,) = evaluate.paired_comparisons(a + b)
    assert (c["policy"], c["versus"], c["seeds"]) == ("a", "b", 10)
    assert (c["faster"], c["slower"], c["ties"]) == (7, 1, 2)
    assert c["sign_test_p"] == pytest.approx(2 * (1 + 8) / 256)  # 2·P(Bin(8, ½) ≤ 1)
    # paired restricted times a − b: −1 on seeds 0-6, 0 on 7, +8 on 8, 60 − 60 on 9
    d = np.array([-1.0] * 7 + [0.0, 8.0, 0.0])
    diff = c["restricted_mean_difference_s"]
    assert diff["estimate"] == pytest.approx(0.1)
    assert diff["high"] - diff["estimate"] == pytest.approx(2.2621571627 * d.std(ddof=1) / math.sqrt(10), rel=1e-6)
    line = evaluate.paired_lines([c])[0]
    assert line.endswith(f"restricted mean +0.1 s [{diff['low']:+.1f}, {diff['high']:+.1f}]")


def test_censored_majority_gives_an_infinite_median():
    records = [_record("b", 0, 3.0)] + [_record("b", s, None) for s in range(1, 4)]
    assert math.isinf(evaluate.summarise(records)["b @ CoopMCL-Localize-v0"]["time_to_success_s"]["estimate"])


def test_mean_curve_carries_the_last_value_forward():
    short = _record("c", 0, 2.0)  # ends at 2 s with error 3.0
    long = _record("c", 1, None)
    curve = evaluate.mean_curve([short, long], 5.0)
    assert curve["t"] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert curve["mean"][4] == pytest.approx((3.0 + 1.0) / 2)
    assert curve["low"][0] <= curve["mean"][0] <= curve["high"][0]


def test_wilson_interval_edges():
    assert evaluate.wilson_interval(0, 20)[0] == 0.0
    assert evaluate.wilson_interval(20, 20)[1] == 1.0
    low, high = evaluate.wilson_interval(10, 20)
    assert low == pytest.approx(1 - high)


def _args(**kw) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    evaluate.add_parser(parser.add_subparsers())
    argv = ["evaluate"]
    for key, value in kw.items():
        argv += [f"--{key.replace('_', '-')}", str(value)]
    return parser.parse_args(argv)


def test_end_to_end_two_episodes(tmp_path, capsys):
    out = tmp_path / "eval.json"
    config = json.dumps({"time_limit": 6.0, "particles": 200})
    code = evaluate.run(
        _args(
            policy="random-walk,lookahead",
            env="CoopMCL-Localize-v0",
            config=config,
            episodes=2,
            seed=0,
            json=str(out),
            plots=str(tmp_path / "plots"),
        )
    )
    assert code == 0
    report = json.loads(out.read_text())
    assert report["episodes_finished"] == 4 and not report["interrupted"]
    for name in ("random-walk @ CoopMCL-Localize-v0", "lookahead @ CoopMCL-Localize-v0"):
        entry = report["summary"][name]
        assert entry["episodes"] == 2 and entry["seeds"] == [0, 1]
        assert 0.0 <= entry["success_rate"]["estimate"] <= 1.0
    assert (tmp_path / "plots" / "sample_error_CoopMCL-Localize-v0.png").stat().st_size > 0
    assert (tmp_path / "eval.json.episodes.jsonl").read_text().count("\n") == 4
    out = capsys.readouterr().out
    assert "median time" in out and "paired, seed by seed" in out and "sign test p" in out


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"policy": "nope"}, r"--policy: unknown \['nope'\]; choose from .*lookahead"),
        ({"policy": "lookahead", "env": "CoopMCL-Nope-v0"}, r"--env: unknown .*CoopMCL-Localize-v0"),
        ({"policy": "lookahead", "episodes": 0}, r"--episodes must be >= 1"),
        ({"policy": "lookahead", "jobs": 0}, r"--jobs must be >= 1"),
        ({"policy": "lookahead", "config": "{not json"}, r"--config: not valid JSON"),
        ({"policy": "lookahead", "config": '{"partcles": 10}'}, r"did you mean 'particles'"),
        ({"policy": "lookahead", "ppo_model": "m.zip"}, r"--ppo-model is for one of --policy ppo, .*none of them"),
        ({"policy": "ppo,ppo-skills", "ppo_model": "m.zip"}, r"asked for ppo, ppo-skills"),
        ({"policy": "ppo-skills", "ppo_model": "nowhere.zip"}, r"--ppo-model nowhere\.zip: no such file"),
    ],
)
def test_bad_input_is_a_clear_error(kw, message):
    with pytest.raises(SystemExit, match=message):
        evaluate.run(_args(**kw))


def test_unwritable_output_folder_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(SystemExit, match=r"--plots .*cannot write"):
        evaluate.run(_args(policy="lookahead", episodes=1, plots=str(blocker / "sub")))


def test_interrupt_keeps_the_finished_episodes(monkeypatch):
    calls = {"n": 0}

    def fake(task):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return _record(task[0], task[2], 2.0)

    monkeypatch.setattr(evaluate, "_task", fake)
    report = evaluate.evaluate(["a"], ["CoopMCL-Localize-v0"], None, 5, 0, 1)
    assert report["interrupted"] and report["episodes_finished"] == 2
    assert report["summary"]["a @ CoopMCL-Localize-v0"]["episodes"] == 2


def _episode_or_die(task: tuple) -> dict:
    """A stand-in for one episode in a worker process: seed 2's worker is killed (SIGKILL)."""
    import os
    import signal
    import time

    policy, _, seed, *_ = task
    if seed == 2:
        time.sleep(0.5)  # let the first episodes finish first
        os.kill(os.getpid(), signal.SIGKILL)
    return _record(policy, seed, 5.0)


def test_a_killed_worker_stops_the_run_with_a_message_and_the_finished_episodes_kept(tmp_path, monkeypatch, capsys):
    from train.cli import main

    monkeypatch.setattr(evaluate, "_task", _episode_or_die)
    out = tmp_path / "eval.json"
    code = main(["evaluate", "--policy", "lookahead", "--episodes", "6", "--jobs", "2", "--json", str(out)])
    err = capsys.readouterr().err
    assert code == 1
    assert "coopmcl evaluate: worker process " in err and "was killed by signal 9 (SIGKILL)" in err
    log = tmp_path / "eval.json.episodes.jsonl"
    finished = [json.loads(line) for line in log.read_text().splitlines()]
    assert f"the {len(finished)} finished episodes are in {log}" in err
    assert {r["seed"] for r in finished} <= {0, 1, 3, 4, 5} and 2 not in {r["seed"] for r in finished}
