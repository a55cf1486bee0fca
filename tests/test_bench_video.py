"""``coopmcl bench video``'s figures: every part of recording timed, on a short episode."""

from __future__ import annotations

import pytest

from train.bench_video import COLUMNS, PARTS, bench_video_report


def test_every_part_of_recording_is_timed():
    report = bench_video_report(repeats=1, time_limit=0.5, modes=("geometric",))
    measured = report["measured"][0]
    assert measured["mode"] == "geometric" and measured["steps"] == 5
    parts = measured["ms_per_step"]
    assert set(parts) == set(PARTS)
    for part, clocks in parts.items():
        assert clocks["wall"] > 0 and clocks["caller"] > 0, part
    assert parts["record"]["wall"] > parts["step"]["wall"] and parts["record_inline"]["wall"] > parts["step"]["wall"]
    for part in ("encode_inline", "encode_threaded", "record_inline", "record"):
        assert parts[part]["ffmpeg"] > 0, part  # the encoder's CPU, counted once it has exited
    assert parts["encode_threaded"]["others"] > 0  # the writer thread's
    rows = {row["name"]: row for row in report["rows"]}
    assert next(iter(rows)) == "geometric: env step" and set(COLUMNS) <= set(rows["geometric: render"])
    recorded = rows["geometric: step + record (RecordEpisodes)"]
    assert recorded["over_the_step_ms"] == pytest.approx(recorded["wall_ms"] - rows["geometric: env step"]["wall_ms"])
