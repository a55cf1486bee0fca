"""Recording episodes: MP4 videos read back (frame count, size), Foxglove MCAP files read back
with the ``mcap`` reader (channels, schemas, message counts, time order), recording leaves an
episode unchanged, and Gymnasium's own RecordVideo works on every registered id."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
import pytest
from mcap.reader import make_reader

from coopmcl_env.recording import RecordEpisodes, VideoWriter
from coopmcl_env.recording.foxglove_mcap import describe, topics_of
from coopmcl_env.registration import ENV_SPECS
from train import evaluate

SHORT = 2.0  # seconds of simulated time: 20 steps


def _video_facts(path: Path) -> tuple[int, tuple[int, int]]:
    reader = imageio.get_reader(path)
    try:
        return reader.count_frames(), tuple(reader.get_meta_data()["size"])
    finally:
        reader.close()


def _messages(path: Path) -> list[tuple[str, str, int, bytes]]:
    """(topic, schema name, log time ns, data) of every message, in file order."""
    with open(path, "rb") as stream:
        return [
            (channel.topic, schema.name if schema else "", message.log_time, message.data)
            for schema, channel, message in make_reader(stream).iter_messages(log_time_order=False)
        ]


def _run(env: gym.Env, seed: int = 0) -> int:
    env.reset(seed=seed)
    env.action_space.seed(seed)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        done = terminated or truncated
    return steps


def test_video_writer_pads_odd_frames_and_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "odd.mp4"
    with VideoWriter(path, fps=10) as video:
        for k in range(7):
            video.append(np.full((33, 45, 3), 20 * k, dtype=np.uint8))
        with pytest.raises(ValueError, match="size"):
            video.append(np.zeros((10, 10, 3), dtype=np.uint8))
    assert _video_facts(path) == (7, (46, 34))  # (width, height), padded to even


@pytest.mark.parametrize("queue_frames", [0, 2])
def test_video_writer_writes_every_frame_in_order(tmp_path: Path, queue_frames: int) -> None:
    path = tmp_path / "frames.mp4"
    frame = np.zeros((64, 80, 3), dtype=np.uint8)
    shades = []
    with VideoWriter(path, fps=10, queue_frames=queue_frames) as video:
        for k in range(40):
            frame[:] = 6 * k  # one array, changed after each append: the writer keeps its own copy
            shades.append(6 * k)
            video.append(frame)
        assert video.frames == 40
    assert _video_facts(path) == (40, (80, 64))
    reader = imageio.get_reader(path)
    try:
        read = [float(np.mean(image)) for image in reader]
    finally:
        reader.close()
    assert np.allclose(read, shades, atol=3)


class _BrokenPipe:
    """An ffmpeg pipe that takes ``good`` frames, then fails."""

    def __init__(self, good: int) -> None:
        self.good = good
        self.closed = False

    def send(self, frame: object) -> None:
        if frame is None:
            return
        if self.good == 0:
            raise BrokenPipeError("ffmpeg went away")
        self.good -= 1

    def close(self) -> None:
        self.closed = True


def _failing_writer(path: Path, monkeypatch: pytest.MonkeyPatch, good: int) -> tuple[VideoWriter, list[_BrokenPipe]]:
    pipes: list[_BrokenPipe] = []

    def write_frames(*args: object, **kwargs: object) -> _BrokenPipe:
        pipes.append(_BrokenPipe(good))
        return pipes[-1]

    import imageio_ffmpeg

    monkeypatch.setattr(imageio_ffmpeg, "write_frames", write_frames)
    return VideoWriter(path, fps=10, queue_frames=2), pipes


def test_an_error_in_the_writer_thread_is_raised_at_close(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    video, pipes = _failing_writer(tmp_path / "broken.mp4", monkeypatch, good=4)
    for _ in range(5):  # the fifth fails in the thread, after its append returned
        video.append(np.zeros((8, 8, 3), dtype=np.uint8))
    with pytest.raises(BrokenPipeError, match="ffmpeg went away") as raised:
        video.close()
    assert any("writer thread" in note for note in getattr(raised.value, "__notes__", []))
    assert pipes[0].closed
    video.close()  # raised once: closing again is a no-op


def test_an_error_in_the_writer_thread_is_raised_by_the_next_append(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    video, _ = _failing_writer(tmp_path / "broken.mp4", monkeypatch, good=0)
    video.append(np.zeros((8, 8, 3), dtype=np.uint8))
    with pytest.raises(BrokenPipeError):
        for _ in range(100):  # the thread fails on the first frame; an append after that raises it
            video.append(np.zeros((8, 8, 3), dtype=np.uint8))
            time.sleep(0.01)
    video.close()  # raised already: not again


@pytest.mark.parametrize("mode", ["geometric", "image"])
def test_an_episode_is_recorded_as_video_and_mcap(tmp_path: Path, mode: str) -> None:
    env = gym.make(
        "coopmcl_env:CoopMCL-Localize-v0",
        render_mode="rgb_array",
        config={"time_limit": SHORT, "cameras": {"mode": mode}, "success": {"position_m": 1e-6}},
    )
    recorder = RecordEpisodes(env, tmp_path / "video", tmp_path / "mcap", name="ep", camera_images=True)
    steps = _run(recorder)
    frame = recorder.render()
    recorder.close()
    assert steps == round(SHORT / 0.1)
    assert _video_facts(tmp_path / "video/ep.mp4") == (steps + 1, (frame.shape[1], frame.shape[0]))

    path = tmp_path / "mcap/ep.mcap"
    summary = describe(path)
    channels = summary["channels"]
    cameras = env.unwrapped.camera_ids
    assert set(channels) == set(topics_of(cameras))
    schemas = {topic: c["schema"] for topic, c in channels.items()}
    assert schemas["/map"] == "foxglove.Grid"
    assert schemas["/truth/pose"] == schemas["/estimate/pose"] == "foxglove.PoseInFrame"
    assert schemas["/estimate/particles"] == "foxglove.PosesInFrame"
    assert schemas["/scan"] == "foxglove.LaserScan"
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    assert schemas["/cameras"] == "foxglove.SceneUpdate"
    for cid in cameras:
        assert schemas[f"/camera/{cid}/image"] == "foxglove.CompressedImage"
        assert schemas[f"/camera/{cid}/view"] == "foxglove.Grid"
        assert schemas[f"/camera/{cid}/annotations"] == "foxglove.ImageAnnotations"
        assert channels[f"/camera/{cid}/detection"]["encoding"] == "json"
    counts = {topic: c["messages"] for topic, c in channels.items()}
    assert counts["/map"] == 1
    for topic in ("/truth/pose", "/estimate/pose", "/estimate/particles", "/status"):
        assert counts[topic] == steps + 1, topic  # after the reset and after each step
    assert counts["/reward"] == steps
    assert counts["/scan"] == steps + 1  # the laser's 10 Hz: one scan a tick, and one at the reset
    assert counts["/tf"] == counts["/scan"] + steps + 1
    for cid in cameras:
        reports = counts[f"/camera/{cid}/detection"]
        assert reports > 0
        assert counts[f"/camera/{cid}/image"] == reports  # a frame per report, both modes
        assert counts[f"/camera/{cid}/annotations"] == reports

    messages = _messages(path)
    assert len(messages) == summary["messages"]
    times = np.array([m[2] for m in messages])
    assert np.all(np.diff(times) >= 0)  # written in time order
    assert times[0] == 0 and math.isclose(times[-1] / 1e9, SHORT, abs_tol=0.2)  # the simulated clock
    status = [json.loads(m[3]) for m in messages if m[0] == "/status"]
    status_times = [m[2] for m in messages if m[0] == "/status"]
    assert [s["step"] for s in status] == list(range(steps + 1))
    assert all(abs(s["time_s"] * 1e9 - t) < 1e3 for s, t in zip(status, status_times, strict=True))
    reward = [json.loads(m[3]) for m in messages if m[0] == "/reward"]
    assert all(math.isclose(r["total"], sum(r["terms"].values()), abs_tol=1e-9) for r in reward)
    jpeg = next(m[3] for m in messages if m[0] == f"/camera/{cameras[0]}/image")
    assert b"\xff\xd8\xff" in jpeg  # a JPEG inside the protobuf message


def test_recording_does_not_change_the_episode(tmp_path: Path) -> None:
    config = {"time_limit": 3.0}
    plain = evaluate.run_episode("lookahead", "CoopMCL-Localize-v0", 3, config)
    recorded = evaluate.run_episode(
        "lookahead", "CoopMCL-Localize-v0", 3, config, None, {"video": str(tmp_path), "mcap": str(tmp_path)}
    )
    cost = recorded.pop("recording")
    for record in (plain, recorded):
        record.pop("wall_s")
    assert recorded == plain
    assert cost["steps"] == plain["steps"] and cost["render_ms_per_step"] > 0 and cost["mcap_ms_per_step"] > 0
    stem = "lookahead_CoopMCL-Localize-v0_seed3"
    assert {p.name for p in tmp_path.iterdir()} == {f"{stem}.mp4", f"{stem}.mcap"}
    assert _video_facts(tmp_path / f"{stem}.mp4")[0] == plain["steps"] + 1


def test_a_video_needs_rgb_array_frames(tmp_path: Path) -> None:
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0")
    with pytest.raises(ValueError, match="rgb_array"):
        RecordEpisodes(env, video_dir=tmp_path)
    env.close()


def test_each_episode_gets_its_own_files(tmp_path: Path) -> None:
    env = gym.make("coopmcl_env:CoopMCL-Localize-v0", config={"time_limit": 0.5})
    recorder = RecordEpisodes(env, mcap_dir=tmp_path, name="run")
    for seed in (0, 1):
        _run(recorder, seed)
    recorder.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run-1.mcap", "run.mcap"]
    assert env.unwrapped.robot.listener is env.unwrapped  # the runtime's own listener is back
    channels = describe(tmp_path / "run.mcap")["channels"]  # geometric mode: detections, no images
    assert set(channels) == set(topics_of(env.unwrapped.camera_ids, images=False))


@pytest.mark.parametrize("env_id", sorted(ENV_SPECS))
def test_gymnasium_record_video_works_on_every_id(tmp_path: Path, env_id: str) -> None:
    env = gym.make(f"coopmcl_env:{env_id}", render_mode="rgb_array", config={"time_limit": 0.5})
    env = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda k: k == 0, disable_logger=True)
    steps = _run(env)
    env.close()
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1
    assert _video_facts(videos[0])[0] == steps + 1


def test_demo_records_a_video_and_an_mcap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from train.cli import main

    assert main(["demo", "--out", str(tmp_path), "--time-limit", "3", "--video", "--mcap"]) == 0
    summary = json.loads((tmp_path / "demo.json").read_text())
    episode = summary["recorded_episode"]
    assert episode["steps"] == 30 and episode["duration_s"] == 3.0
    frames, size = _video_facts(tmp_path / "demo.mp4")
    assert frames == episode["steps"] + 1 and size[0] > 0 and size[1] > 0
    channels = describe(tmp_path / "demo.mcap")["channels"]
    for topic in ("/scan", "/estimate/particles", "/truth/pose", "/estimate/pose", "/camera/cam1/image"):
        assert channels[topic]["messages"] > 0, topic
    assert channels["/camera/cam1/image"]["schema"] == "foxglove.CompressedImage"
    assert json.loads(capsys.readouterr().out)["recorded_episode"]["files"]
