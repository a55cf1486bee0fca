"""``coopmcl bench video``'s figures: every part of recording timed, on a short episode."""

from __future__ import annotations

from train.bench_video import bench_video_report


def test_every_part_of_recording_is_timed():
    report = bench_video_report(repeats=1, time_limit=0.5, modes=("geometric",))
    measured = report["measured"][0]
    assert measured["mode"] == "geometric" and measured["steps"] == 5
    parts = measured["ms_per_step"]
    for part in ("step", "render", "encode_inline", "encode_threaded", "record_inline", "record"):
        assert parts[part] > 0, part
    assert parts["record"] > parts["step"] and parts["record_inline"] > parts["step"]
    names = [row["name"] for row in report["rows"]]
    assert names[0] == "geometric: env step" and "geometric: step + record (RecordEpisodes)" in names
    assert all(row["unit"].startswith("ms/") for row in report["rows"])
