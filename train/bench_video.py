"""``coopmcl bench video``: what recording an episode's video costs per step, by part.

Each repeat is one episode of ``CoopMCL-Localize-v0`` at the defaults (400 particles, two
cameras), success switched off so that it lasts its whole time limit, driven by seeded random
actions; every part is timed on the same episode (same seed) in the same repeat:

* ``env step``: the step alone, nothing rendered;
* ``render``: ``env.render()`` alone, called after each step (the step not counted);
* ``encode``: the episode's frames handed to a :class:`~coopmcl_env.recording.VideoWriter`
  and the file finished, without stepping: in the caller (``queue_frames=0``: converting to
  YUV and piping to ffmpeg before ``append`` returns) and through the writer thread (the
  caller's share: queueing the frames, then waiting for the rest at ``close``);
* ``step + record``: a :class:`~coopmcl_env.recording.RecordEpisodes` episode (step, render,
  encode on the writer thread), and the same loop with the encoding in the caller; with this
  process's CPU time and ffmpeg's (another process) per step beside the wall time.

Figures are ms per step (one frame a step), medians over the repeats. The process is not pinned
to one core, unlike the other suites: the writer thread and ffmpeg overlap with stepping only
on a core of their own. Run it under ``taskset -c 0`` to see everything on one core. numba is
single-threaded, as in the other suites.
"""

from __future__ import annotations

import os
import resource
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from train.timing import row

ENV_ID = "CoopMCL-Localize-v0"
MODES = ("geometric", "image")
_KEPT_FRAMES = 50  # the frames kept for the encode-alone rows (replayed back and forth)


def _make_env(mode: str, time_limit: float) -> Any:
    import gymnasium as gym

    import coopmcl_env  # noqa: F401  (registers the ids)

    config = {"time_limit": time_limit, "cameras": {"mode": mode}, "success": {"position_m": 1e-9}}
    return gym.make(f"coopmcl_env:{ENV_ID}", render_mode="rgb_array", config=config)


def _children_cpu_s() -> float:
    """CPU seconds of this process's finished children (ffmpeg, once its writer is closed)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _writer(path: Path, fps: float, queue_frames: int | None) -> Any:
    """A VideoWriter; ``queue_frames`` None: the writer's default (as RecordEpisodes makes it)."""
    from coopmcl_env.recording import VideoWriter

    return VideoWriter(path, fps) if queue_frames is None else VideoWriter(path, fps, queue_frames=queue_frames)


def _step_only(env: Any, seed: int) -> float:
    """Wall seconds of one whole episode, its reset included (as in the recorded rows), nothing
    rendered."""
    started = time.perf_counter()
    env.reset(seed=seed)
    spent, done = time.perf_counter() - started, False
    env.action_space.seed(seed)
    while not done:
        action = env.action_space.sample()
        started = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        spent += time.perf_counter() - started
        done = terminated or truncated
    return spent


def _render_only(env: Any, seed: int) -> tuple[float, int, list[Any]]:
    """Wall seconds of rendering after the reset and after each step of one episode, the frame
    count, and the first frames (kept for the encode rows)."""
    env.reset(seed=seed)
    env.action_space.seed(seed)
    started = time.perf_counter()
    frames = [env.render()]
    spent, count, done = time.perf_counter() - started, 1, False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        started = time.perf_counter()
        frame = env.render()
        spent += time.perf_counter() - started
        count += 1
        if len(frames) < _KEPT_FRAMES:
            frames.append(frame)
        done = terminated or truncated
    return spent, count, frames


def _encode_only(frames: list[Any], count: int, path: Path, fps: float, queue_frames: int | None) -> dict[str, float]:
    """``count`` frames (``frames`` played back and forth, so that each follows a neighbour)
    through a writer, the file finished: the caller's wall seconds, ffmpeg's CPU seconds."""
    order = list(range(len(frames))) + list(range(len(frames) - 2, 0, -1))
    children = _children_cpu_s()
    started = time.perf_counter()
    writer = _writer(path, fps, queue_frames)
    for k in range(count):
        writer.append(frames[order[k % len(order)]])
    writer.close()
    return {"wall_s": time.perf_counter() - started, "ffmpeg_cpu_s": _children_cpu_s() - children}


def _record_inline(env: Any, seed: int, path: Path, fps: float) -> dict[str, float]:
    """One episode stepped, rendered and encoded in the caller (the writer without its thread)."""
    children, cpu = _children_cpu_s(), time.process_time()
    started = time.perf_counter()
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
    return {
        "wall_s": time.perf_counter() - started,
        "cpu_s": time.process_time() - cpu,
        "ffmpeg_cpu_s": _children_cpu_s() - children,
    }


def _record_episodes(env: Any, seed: int, folder: Path) -> dict[str, float]:
    """One episode through :class:`RecordEpisodes` (the writer thread encodes)."""
    from coopmcl_env.recording import RecordEpisodes

    children, cpu = _children_cpu_s(), time.process_time()
    started = time.perf_counter()
    recorder = RecordEpisodes(env, video_dir=folder, name=f"record-{seed}")
    recorder.reset(seed=seed)
    recorder.action_space.seed(seed)
    done = False
    while not done:
        _, _, terminated, truncated, _ = recorder.step(recorder.action_space.sample())
        done = terminated or truncated
    # The file was finished at the episode's end; recorder.close() would close the env as well.
    return {
        "wall_s": time.perf_counter() - started,
        "cpu_s": time.process_time() - cpu,
        "ffmpeg_cpu_s": _children_cpu_s() - children,
    }


def measure_video_costs(mode: str, time_limit: float = 30.0, repeats: int = 3) -> dict[str, Any]:
    """Per-step costs (ms, medians over ``repeats`` episodes, seeds 0, 1, …) of stepping,
    rendering, encoding and recording one ``mode`` episode of ``time_limit`` seconds."""
    runs: dict[str, list[float]] = {}

    def keep(name: str, seconds: float, per: int) -> None:
        runs.setdefault(name, []).append(1e3 * seconds / per)

    env = _make_env(mode, time_limit)
    fps = float(env.metadata.get("render_fps", 10))
    with tempfile.TemporaryDirectory(prefix="coopmcl-bench-video-") as tmp:
        folder = Path(tmp)
        warm_env = _make_env(mode, 1.0)
        warm_frames = _render_only(warm_env, 0)[2]  # first renders, numba caches, ffmpeg's start
        warm_env.close()
        _encode_only(warm_frames, len(warm_frames), folder / "warm.mp4", fps, None)
        for seed in range(repeats):
            steps_s = _step_only(env, seed)
            render_s, frames_count, frames = _render_only(env, seed)
            steps = frames_count - 1
            keep("step", steps_s, steps)
            keep("render", render_s, frames_count)
            inline = _encode_only(frames, frames_count, folder / "inline.mp4", fps, 0)
            keep("encode_inline", inline["wall_s"], frames_count)
            keep("ffmpeg_cpu_per_frame", inline["ffmpeg_cpu_s"], frames_count)
            threaded = _encode_only(frames, frames_count, folder / "threaded.mp4", fps, None)
            keep("encode_threaded", threaded["wall_s"], frames_count)
            del frames
            recorded = _record_inline(env, seed, folder / "record-inline.mp4", fps)
            keep("record_inline", recorded["wall_s"], steps)
            keep("record_inline_cpu", recorded["cpu_s"], steps)
            keep("record_inline_ffmpeg_cpu", recorded["ffmpeg_cpu_s"], steps)
            recorded = _record_episodes(env, seed, folder)
            keep("record", recorded["wall_s"], steps)
            keep("record_cpu", recorded["cpu_s"], steps)
            keep("record_ffmpeg_cpu", recorded["ffmpeg_cpu_s"], steps)
    env.close()
    medians = {name: statistics.median(values) for name, values in runs.items()}
    return {"mode": mode, "steps": steps, "ms_per_step": medians, "runs": runs}


def _rows(measured: dict[str, Any], repeats: int) -> list[dict[str, Any]]:
    m, mode, steps = measured["ms_per_step"], measured["mode"], measured["steps"]
    basis = f"median of {repeats} episodes of {steps} steps"
    return [
        row(f"{mode}: env step", m["step"], "ms/step", basis),
        row(f"{mode}: render", m["render"], "ms/frame", f"{m['render'] / m['step']:.1f}x the step"),
        row(f"{mode}: encode, in the caller", m["encode_inline"], "ms/frame", "YUV conversion and the pipe to ffmpeg"),
        row(f"{mode}: encode, writer thread", m["encode_threaded"], "ms/frame", "the caller's share (queueing, close)"),
        row(f"{mode}: ffmpeg CPU", m["ffmpeg_cpu_per_frame"], "ms/frame", "another process"),
        row(
            f"{mode}: step + record, encoding in the caller", m["record_inline"], "ms/step",
            f"+{m['record_inline'] - m['step']:.2f} over the step; CPU here {m['record_inline_cpu']:.2f}, "
            f"ffmpeg {m['record_inline_ffmpeg_cpu']:.2f}",
        ),
        row(
            f"{mode}: step + record (RecordEpisodes)", m["record"], "ms/step",
            f"+{m['record'] - m['step']:.2f} over the step; CPU here {m['record_cpu']:.2f}, "
            f"ffmpeg {m['record_ffmpeg_cpu']:.2f}",
        ),
    ]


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
    rows = [r for m in measured for r in _rows(m, repeats)]
    return {"suite": "video", "affinity": affinity, "rows": rows, "measured": measured}
