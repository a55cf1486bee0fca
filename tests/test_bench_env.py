"""``coopmcl bench env``'s figures: steps per second and where a step's time goes."""

from __future__ import annotations

import pytest

from train.bench_env import format_report, measure_steps_per_s


@pytest.mark.parametrize("mode", ["geometric", "image"])
def test_breakdown_accounts_for_the_whole_step(mode):
    r = measure_steps_per_s(mode, steps=40, repeats=1)
    assert r["steps_per_s"] > 0 and len(r["runs"]) == 1
    parts = r["breakdown_us_per_step"]
    assert set(parts) == {"simulator", "filter", "perception", "rest", "total"}
    assert all(parts[p] > 0 for p in ("simulator", "filter", "rest"))
    # perception (marker detection, background subtraction) runs on images only
    assert (parts["perception"] > 50.0) == (mode == "image")
    assert sum(v for k, v in parts.items() if k != "total") == pytest.approx(parts["total"])
    report = {
        "rows": [
            {"name": f"steps_per_s[{mode}]", "value": r["steps_per_s"], "target": ">= 1", "met": True},
            {"name": f"breakdown[{mode}]", "value": parts, "target": "", "met": None},
        ]
    }
    text = format_report(report)
    assert "µs per step, of it:" in text and "simulator" in text and "%" in text


def test_vector_rows_and_their_targets():
    from train.bench_env import VECTOR_TARGETS, measure_vector_rows, vector_targets

    m = measure_vector_rows((1, 2), env_steps=8, repeats=1, warm_up=2, single_envs=2)
    assert [r["num_envs"] for r in m["rows"]] == [1, 2] and m["memory_num_envs"] == 2
    for r in m["rows"]:
        assert r["native_steps_per_s"] > 0 and r["sync_steps_per_s"] > 0 and r["single_steps_per_s"] > 0
        assert 0 < r["kernels_us_per_step"] < r["timed_us_per_step"]
    assert vector_targets(m) == {}  # N = 32 not measured
    m["rows"].append({**m["rows"][-1], "num_envs": 32})
    targets = vector_targets(m)
    assert set(targets) == set(VECTOR_TARGETS)
    assert all(set(t) == {"measured", "target", "met"} for t in targets.values())


def test_ppo_throughput_by_training_path_and_its_target():
    from train.bench_env import measure_ppo_throughput, ppo_throughput_rows

    config = {"time_limit": 2.0, "filter": {"laser_model": "likelihood_field"}, "particles": 100}
    measured = measure_ppo_throughput((("dummy", 1), ("native", 2)), rollouts=1, config=config,
                                      ppo_overrides={"n_steps": 8, "batch_size": 8, "n_epochs": 1})
    assert [(r["vec"], r["num_envs"], r["decisions"]) for r in measured] == [("dummy", 1, 8), ("native", 2, 16)]
    for r in measured:
        assert r["decisions_per_s"] > 0 and set(r["seconds"]) == {"env", "rollout_rest", "update"}
        assert all(sec > 0 for sec in r["seconds"].values())
        assert sum(r["seconds"].values()) == pytest.approx(r["wall_s"])
    rows, targets = ppo_throughput_rows(measured)
    assert targets["ppo_decisions_per_s"]["measured"] == max(r["decisions_per_s"] for r in measured)
    assert set(targets["ppo_decisions_per_s"]) == {"measured", "target", "met"}
    text = format_report({"rows": rows})
    assert "ppo_throughput[native N=2]" in text and "decisions/s" in text and "update" in text
