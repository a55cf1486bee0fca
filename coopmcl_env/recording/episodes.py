"""A Gymnasium wrapper that records each episode of a coopmcl env: an MP4 and/or an MCAP."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym

from coopmcl_env.recording.foxglove_mcap import EpisodeMcap
from coopmcl_env.recording.video import VideoWriter
from filters.runtime import ListenerFanout


@dataclass
class RecordingCost:
    """Wall time spent recording one episode, by part (the env's own step time excluded):
    rendering frames, encoding them, and the MCAP recorder (its runtime hooks included).
    ``encode_s`` is the caller's share of the encoding: handing the frames to the video's
    writer thread and waiting for it to finish the file (ffmpeg's and the thread's own work
    overlap with the steps)."""

    steps: int = 0
    render_s: float = 0.0
    encode_s: float = 0.0
    mcap_s: float = 0.0
    files: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        per_step = 1e3 / max(self.steps, 1)
        return {
            "steps": self.steps,
            "render_ms_per_step": self.render_s * per_step,
            "encode_ms_per_step": self.encode_s * per_step,
            "mcap_ms_per_step": self.mcap_s * per_step,
            "files": list(self.files),
        }


class RecordEpisodes(gym.Wrapper):
    """Writes each episode of a coopmcl env to ``video_dir/<name>.mp4`` and/or ``mcap_dir/<name>.mcap``.

    The video is the env's ``rgb_array`` frames (the env must be made with
    ``render_mode="rgb_array"``), one after the reset and one after each step, at the env's
    ``render_fps``, encoded by the :class:`VideoWriter`'s thread while the env steps on. The
    MCAP (:class:`EpisodeMcap`) gets every message the robot receives through its runtime's
    listener and the state after each step. A file is finished when its episode ends
    (terminated or truncated), at the next reset, or at :meth:`close`. Recording reads the env
    and never changes it: an episode recorded is the episode unrecorded, step for step.

    Args:
        env: a coopmcl env (possibly wrapped).
        video_dir: folder of the MP4s (None: no video).
        mcap_dir: folder of the MCAPs (None: no MCAP).
        name: the files' stem; episodes after the first add ``-1``, ``-2``, ….
        camera_images: geometric mode: render the reporting cameras' views into the MCAP (off by
            default: the robot receives no images there, and rendering them is costly).
        fps: the video's frame rate (default: the env's ``render_fps``).
    """

    def __init__(
        self,
        env: gym.Env,
        video_dir: str | Path | None = None,
        mcap_dir: str | Path | None = None,
        name: str = "episode",
        camera_images: bool = False,
        fps: float | None = None,
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not hasattr(base, "robot") or not hasattr(base, "world"):
            raise ValueError(f"RecordEpisodes: {type(base).__name__} is not a coopmcl env")
        if video_dir is not None and env.render_mode != "rgb_array":
            raise ValueError(
                f"RecordEpisodes: a video needs render_mode='rgb_array', the env has {env.render_mode!r}"
            )
        self.video_dir = None if video_dir is None else Path(video_dir)
        self.mcap_dir = None if mcap_dir is None else Path(mcap_dir)
        for folder in (self.video_dir, self.mcap_dir):
            if folder is not None:
                folder.mkdir(parents=True, exist_ok=True)
        self.name = str(name)
        self.camera_images = bool(camera_images)
        self.fps = float(fps if fps is not None else env.metadata.get("render_fps", 10))
        self.episodes = 0
        self.cost = RecordingCost()
        self.costs: list[RecordingCost] = []
        self._video: VideoWriter | None = None
        self._mcap: EpisodeMcap | None = None
        self._listener: Any = None

    def _stem(self) -> str:
        return self.name if self.episodes == 0 else f"{self.name}-{self.episodes}"

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        self._finish()
        base = self.env.unwrapped
        self.cost = RecordingCost()
        stem = self._stem()
        self.episodes += 1
        if self.mcap_dir is not None:
            self._mcap = EpisodeMcap(self.mcap_dir / f"{stem}.mcap", base, camera_images=self.camera_images)
            self._listener = base.robot.listener
            base.robot.listener = ListenerFanout(self._listener, self._mcap)
            self.cost.files.append(str(self._mcap.path))
        try:
            obs, info = self.env.reset(seed=seed, options=options)
        except BaseException:
            self._finish()
            raise
        if self._mcap is not None:
            self._mcap.start()
        if self.video_dir is not None:
            self._video = VideoWriter(self.video_dir / f"{stem}.mp4", self.fps)
            self.cost.files.append(str(self._video.path))
            self._add_frame()
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self._mcap is not None:
            self._mcap.record_step(action, float(reward), info)
        if self._video is not None:
            self._add_frame()
        self.cost.steps += 1
        if terminated or truncated:
            self._finish()
        return obs, reward, terminated, truncated, info

    def _add_frame(self) -> None:
        assert self._video is not None
        started = time.perf_counter()
        frame = self.env.render()
        rendered = time.perf_counter()
        self._video.append(frame)  # type: ignore[arg-type]
        self.cost.render_s += rendered - started
        self.cost.encode_s += time.perf_counter() - rendered

    def _finish(self) -> None:
        """Close the episode's files (and hand the runtime its own listener back)."""
        if self._mcap is None and self._video is None:
            return
        if self._mcap is not None:
            self.env.unwrapped.robot.listener = self._listener
            self._mcap.close()
            self.cost.mcap_s = self._mcap.busy_s
            self._mcap = None
        if self._video is not None:
            video, self._video = self._video, None  # not closed twice if closing raises
            started = time.perf_counter()
            video.close()  # raises what went wrong in its writer thread, if anything did
            self.cost.encode_s += time.perf_counter() - started
        self.costs.append(self.cost)

    def close(self) -> None:
        self._finish()
        super().close()
