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
