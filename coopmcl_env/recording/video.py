"""H.264 MP4 videos written frame by frame through imageio-ffmpeg's own ffmpeg binary."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray


class VideoWriter:
    """An MP4 (H.264, yuv420p: what browsers and players open) fed one RGB frame at a time.

    Frames stream to an ffmpeg process as they come, so an episode is never held in memory;
    they are converted to YUV 4:2:0 here (OpenCV, cheaper than ffmpeg's own conversion and half
    the bytes through the pipe). Every frame must have the first frame's size; odd sizes are
    padded to even (white), as 4:2:0 chroma needs.

    Args:
        path: the ``.mp4`` to write (its folder must exist; replaced if it exists).
        fps: frames per second of playback.
        crf: x264's constant rate factor (lower: better and bigger; 23 is x264's default).
        preset: x264's speed preset (``veryfast``: small files at a few ms per frame).
        threads: x264 encoder threads (1 keeps the encoder off the cores a parallel job uses).
    """

    def __init__(
        self, path: str | Path, fps: float, crf: int = 23, preset: str = "veryfast", threads: int = 1
    ) -> None:
        if not (fps > 0):
            raise ValueError(f"VideoWriter: fps must be > 0, got {fps!r}")
        self.path = Path(path)
        self.fps = float(fps)
        self.crf = int(crf)
        self.preset = str(preset)
        self.threads = int(threads)
        self.frames = 0
        self.size: tuple[int, int] | None = None  # (height, width) of the frames written
        self._pipe: Any = None

    def _open(self, height: int, width: int) -> None:
        import imageio_ffmpeg

        self._pipe = imageio_ffmpeg.write_frames(
            str(self.path),
            (width, height),
            pix_fmt_in="yuv420p",
            pix_fmt_out="yuv420p",
            fps=self.fps,
            codec="libx264",
            quality=None,  # the -crf below instead
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=["-preset", self.preset, "-crf", str(self.crf), "-threads", str(self.threads)],
        )
        self._pipe.send(None)  # start ffmpeg

    def append(self, frame: NDArray[np.uint8]) -> None:
        """Add one (H, W, 3) uint8 RGB frame."""
        image = np.asarray(frame)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"VideoWriter: a frame must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}")
        pad_h, pad_w = image.shape[0] % 2, image.shape[1] % 2
        if pad_h or pad_w:
            image = np.pad(image, ((0, pad_h), (0, pad_w), (0, 0)), constant_values=255)
        size = (int(image.shape[0]), int(image.shape[1]))
        if self.size is None:
            self.size = size
            self._open(*size)
        elif size != self.size:
            raise ValueError(f"VideoWriter {self.path.name}: frame of size {size}, the video's is {self.size}")
        self._pipe.send(cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2YUV_I420))
        self.frames += 1

    def close(self) -> None:
        """Finish the file (waits for ffmpeg to write the last frames)."""
        if self._pipe is not None:
            self._pipe.close()
            self._pipe = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
