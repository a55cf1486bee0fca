"""``coopmcl bench video``: what recording an episode's video costs per step, by part.

Each repeat is one episode of ``CoopMCL-Localize-v0`` at the defaults (400 particles, two
cameras), success switched off so that it lasts its whole time limit, driven by seeded random
actions; every part is timed on the same episode (same seed) in the same repeat:

* ``env step``: the step alone, nothing rendered;
* ``render``: ``env.render()`` alone, called after each step (the step not counted);
* ``encode``: the episode's frames handed to a :class:`~coopmcl_env.recording.VideoWriter`
  and the file finished, without stepping: in the caller (``queue_frames=0``: converting to
  YUV and piping to ffmpeg before ``append`` returns) and through the writer thread (the
  caller queues the frames, then waits for the rest at ``close``);
* ``step + record``: a :class:`~coopmcl_env.recording.RecordEpisodes` episode (step, render,
  encode on the writer thread), and the same loop with the encoding in the caller.

Figures are ms per step (one frame a step), medians over the repeats: the wall time, what the
recording adds to the step's, and the CPU time of the calling thread, of the process's other
threads (the writer thread's conversion and piping) and of ffmpeg (another process). On a
machine with a free core the caller waits for its own CPU time only, the rest overlapping; on a
busy one, the CPU times add up. The process is not pinned to one core, unlike the other suites:
run it under ``taskset -c 0`` to put everything on one core. numba is single-threaded, as in
the other suites.
"""

from __future__ import annotations

import os
import resource
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ENV_ID = "CoopMCL-Localize-v0"
MODES = ("geometric", "image")
_KEPT_FRAMES = 50  # the frames kept for the encode-alone rows (replayed back and forth)


def _make_env(mode: str, time_limit: float) -> Any:
    import gymnasium as gym

    import coopmcl_env  # noqa: F401  (registers the ids)

    config = {"time_limit": time_limit, "cameras": {"mode": mode}, "success": {"position_m": 1e-9}}
    return gym.make(f"coopmcl_env:{ENV_ID}", render_mode="rgb_array", config=config)


@dataclass
class _Spent:
    """Seconds accumulated over timed spans: wall, this (the calling) thread's CPU, the process's
    other threads' CPU (the writer thread, OpenCV's) and finished children's CPU (ffmpeg)."""

    wall: float = 0.0
    caller: float = 0.0
    others: float = 0.0
    ffmpeg: float = 0.0
    _marks: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @staticmethod
    def _now() -> tuple[float, float, float, float]:
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        return (
            time.perf_counter(), time.thread_time(), time.process_time(), children.ru_utime + children.ru_stime
        )

    def start(self) -> None:
        self._marks = self._now()

    def stop(self) -> None:
        wall, caller, process, ffmpeg = (b - a for a, b in zip(self._marks, self._now(), strict=True))
        self.wall += wall
        self.caller += caller
        self.others += max(process - caller, 0.0)
        self.ffmpeg += ffmpeg


def _writer(path: Path, fps: float, queue_frames: int | None) -> Any:
    """A VideoWriter; ``queue_frames`` None: the writer's default (as RecordEpisodes makes it)."""
    from coopmcl_env.recording import VideoWriter

    return VideoWriter(path, fps) if queue_frames is None else VideoWriter(path, fps, queue_frames=queue_frames)


def _step_only(env: Any, seed: int) -> _Spent:
    """One whole episode, its reset included (as in the recorded rows), nothing rendered."""
    spent = _Spent()
    spent.start()
    env.reset(seed=seed)
    spent.stop()
    env.action_space.seed(seed)
    done = False
    while not done:
        action = env.action_space.sample()
        spent.start()
        _, _, terminated, truncated, _ = env.step(action)
        spent.stop()
        done = terminated or truncated
    return spent


def _render_only(env: Any, seed: int) -> tuple[_Spent, int, list[Any]]:
    """Rendering after the reset and after each step of one episode (the steps not counted), the
    frame count, and the first frames (kept for the encode rows)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    spent = _Spent()
    spent.start()
    frames = [env.render()]
    spent.stop()
    count, done = 1, False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        spent.start()
        frame = env.render()
        spent.stop()
        count += 1
        if len(frames) < _KEPT_FRAMES:
            frames.append(frame)
        done = terminated or truncated
    return spent, count, frames


def _encode_only(frames: list[Any], count: int, path: Path, fps: float, queue_frames: int | None) -> _Spent:
    """``count`` frames (``frames`` played back and forth, so that each follows a neighbour)
    through a writer, the file finished."""
    order = list(range(len(frames))) + list(range(len(frames) - 2, 0, -1))
    spent = _Spent()
    spent.start()
    writer = _writer(path, fps, queue_frames)
    for k in range(count):
        writer.append(frames[order[k % len(order)]])
    writer.close()
    spent.stop()
    return spent


def _record_inline(env: Any, seed: int, path: Path, fps: float) -> _Spent:
    """One episode stepped, rendered and encoded in the caller (the writer without its thread)."""
    spent = _Spent()
    spent.start()
    writer = _writer(path, fps, 0)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    writer.append(env.render())
    done = False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        writer.append(env.render())
        done = terminated or truncated
    writer.close()
    spent.stop()
    return spent


def _record_episodes(env: Any, seed: int, folder: Path) -> _Spent:
    """One episode through :class:`RecordEpisodes` (the writer thread encodes)."""
    from coopmcl_env.recording import RecordEpisodes

    spent = _Spent()
    spent.start()
    recorder = RecordEpisodes(env, video_dir=folder, name=f"record-{seed}")
    recorder.reset(seed=seed)
    recorder.action_space.seed(seed)
    done = False
    while not done:
        _, _, terminated, truncated, _ = recorder.step(recorder.action_space.sample())
        done = terminated or truncated
    # The file was finished at the episode's end; recorder.close() would close the env as well.
    spent.stop()
    return spent


PARTS = {
    "step": "env step",
    "render": "render",
    "encode_inline": "encode, in the caller",
    "encode_threaded": "encode, writer thread",
    "record_inline": "step + record, encoding in the caller",
    "record": "step + record (RecordEpisodes)",
}
"""The parts timed, and their names in the table."""


def measure_video_costs(mode: str, time_limit: float = 30.0, repeats: int = 3) -> dict[str, Any]:
    """Per-step costs (ms, medians over ``repeats`` episodes, seeds 0, 1, …) of stepping,
    rendering, encoding and recording one ``mode`` episode of ``time_limit`` seconds: wall time,
    the calling thread's CPU, the other threads' and ffmpeg's, by part (:data:`PARTS`)."""
    runs: dict[str, dict[str, list[float]]] = {part: {} for part in PARTS}

    def keep(part: str, spent: _Spent, per: int) -> None:
        for clock in ("wall", "caller", "others", "ffmpeg"):
            runs[part].setdefault(clock, []).append(1e3 * getattr(spent, clock) / per)

    env = _make_env(mode, time_limit)
    fps = float(env.metadata.get("render_fps", 10))
    with tempfile.TemporaryDirectory(prefix="coopmcl-bench-video-") as tmp:
        folder = Path(tmp)
        warm_env = _make_env(mode, 1.0)
        warm_frames = _render_only(warm_env, 0)[2]  # first renders, numba caches, ffmpeg's start
        warm_env.close()
        _encode_only(warm_frames, len(warm_frames), folder / "warm.mp4", fps, None)
        for seed in range(repeats):
            stepped = _step_only(env, seed)
            render, frames_count, frames = _render_only(env, seed)
            steps = frames_count - 1
            keep("step", stepped, steps)
            keep("render", render, frames_count)
            keep("encode_inline", _encode_only(frames, frames_count, folder / "inline.mp4", fps, 0), frames_count)
            keep("encode_threaded", _encode_only(frames, frames_count, folder / "thread.mp4", fps, None), frames_count)
            del frames
            keep("record_inline", _record_inline(env, seed, folder / "record-inline.mp4", fps), steps)
            keep("record", _record_episodes(env, seed, folder), steps)
    env.close()
    medians = {part: {clock: statistics.median(v) for clock, v in clocks.items()} for part, clocks in runs.items()}
    return {"mode": mode, "steps": steps, "ms_per_step": medians, "runs": runs}


def _rows(measured: dict[str, Any]) -> list[dict[str, Any]]:
    m, mode = measured["ms_per_step"], measured["mode"]
    rows = []
    for part, name in PARTS.items():
        ms = m[part]
        rows.append(
            {
                "name": f"{mode}: {name}",
                "wall_ms": ms["wall"],
                "over_the_step_ms": ms["wall"] - m["step"]["wall"] if part.startswith("record") else None,
                "caller_cpu_ms": ms["caller"],
                "other_threads_cpu_ms": ms["others"],
                "ffmpeg_cpu_ms": ms["ffmpeg"],
            }
        )
    return rows


COLUMNS = ("name", "wall_ms", "over_the_step_ms", "caller_cpu_ms", "other_threads_cpu_ms", "ffmpeg_cpu_ms")
"""The table's columns: ms per step (a frame a step), wall and CPU by where it is spent."""


def _affinity() -> str:
    """The cores this process may use (numba made single-threaded, as in the other suites)."""
    import numba

    numba.set_num_threads(1)
    try:
        cores = sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return "not pinned"
    if len(cores) == (os.cpu_count() or len(cores)):
        return f"not pinned ({len(cores)} cores: the encoder overlaps on a free one)"
    return f"restricted to core(s) {','.join(map(str, cores))} (ffmpeg and the writer thread too)"


def bench_video_report(
    repeats: int = 3, time_limit: float = 30.0, modes: tuple[str, ...] = MODES
) -> dict[str, Any]:
    """The benchmark as a dict: ``rows`` (the table), ``measured`` (every repeat, by mode)."""
    affinity = _affinity()
    measured = [measure_video_costs(mode, time_limit=time_limit, repeats=repeats) for mode in modes]
    rows = [r for m in measured for r in _rows(m)]
    return {"suite": "video", "affinity": affinity, "rows": rows, "measured": measured}
