"""``coopmcl bench soak``: the long faulty run's chunks, its non-finite count and its targets."""

from __future__ import annotations

import numpy as np
import pytest

from train.bench_soak import bench_soak_report, format_targets, non_finite


def test_non_finite_values_are_found_wherever_an_info_holds_them():
    assert non_finite({"a": 1.0, "b": [np.array([1.0, np.nan]), (float("inf"), 2)], "c": "text"}) == 2
    assert non_finite(np.array([1, 2])) == 0 and non_finite({"d": {"e": -np.inf}}) == 1


def test_a_short_soak_reports_its_chunks_and_targets():
    report = bench_soak_report(steps=240, chunks=3, seed=1, pin=False)
    rows = report["rows"]
    assert [r["chunk"] for r in rows] == [1, 2, 3] and all(r["steps"] == 80 for r in rows)
    assert all(r["steps_per_s"] > 0 and r["rss_mib"] > 50 for r in rows)
    assert set(report["targets"]) == {"rss_growth", "non_finite_values", "speed_drift"}
    assert report["targets"]["non_finite_values"] == {"measured": 0, "target": 0, "met": True}
    assert "resident memory" in format_targets(report)
    with pytest.raises(ValueError, match="chunks >= 2"):
        bench_soak_report(steps=10, chunks=1, pin=False)
