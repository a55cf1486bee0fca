"""H.264 MP4 videos written frame by frame through imageio-ffmpeg's own ffmpeg binary."""

from __future__ import annotations

import queue
import threading
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

_END = None  # what close() queues after the last frame


class VideoWriter:
    """An MP4 (H.264, yuv420p: what browsers and players open) fed one RGB frame at a time.

    Frames stream to an ffmpeg process as they come, so an episode is never held in memory.
    A writer thread converts them to YUV 4:2:0 (OpenCV, cheaper than ffmpeg's own conversion and
    half the bytes through the pipe) and pipes them to ffmpeg, so that the caller goes on while a
    frame is encoded; up to ``queue_frames`` frames wait for it, and ``append`` blocks when that
    many do. :meth:`close` waits for every queued frame to be written and the file finished. An
    error in the writer thread is raised by the next ``append`` or by ``close``. Call ``close``
    (or use a ``with`` block): the thread does not hold the interpreter open, and frames still
    queued when it exits are lost. Every frame must have the first frame's size; odd sizes are
    padded to even (white), as 4:2:0 chroma needs.

    Args:
        path: the ``.mp4`` to write (its folder must exist; replaced if it exists).
        fps: frames per second of playback.
        crf: x264's constant rate factor (lower: better and bigger; 23 is x264's default).
        preset: x264's speed preset (``veryfast``: small files at a few ms per frame).
        threads: x264 encoder threads (1 keeps the encoder off the cores a parallel job uses).
        queue_frames: frames that may wait for the writer thread; 0: no thread, each frame is
            converted and piped before ``append`` returns.
    """

    def __init__(
        self,
        path: str | Path,
        fps: float,
        crf: int = 23,
        preset: str = "veryfast",
        threads: int = 1,
        queue_frames: int = 8,
    ) -> None:
        if not (fps > 0):
            raise ValueError(f"VideoWriter: fps must be > 0, got {fps!r}")
        if int(queue_frames) < 0:
            raise ValueError(f"VideoWriter: queue_frames must be >= 0, got {queue_frames!r}")
        self.path = Path(path)
        self.fps = float(fps)
        self.crf = int(crf)
        self.preset = str(preset)
        self.threads = int(threads)
        self.queue_frames = int(queue_frames)
        self.frames = 0
        """Frames appended (queued or written)."""
        self.size: tuple[int, int] | None = None  # (height, width) of the frames written
        self._pipe: Any = None
        self._queue: queue.Queue[NDArray[np.uint8] | None] | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None  # the writer thread's, once it had one
        self._error_raised = False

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
        self._pipe.send(None)  # start ffmpeg (here, so that a failure to start is raised by append)
        if self.queue_frames > 0:
            self._queue = queue.Queue(maxsize=self.queue_frames)
            self._thread = threading.Thread(
                target=self._write_queued, name=f"VideoWriter {self.path.name}", daemon=True
            )
            self._thread.start()

    def _write(self, image: NDArray[np.uint8]) -> None:
        """Convert one padded RGB frame to YUV 4:2:0 and pipe it to ffmpeg."""
        self._pipe.send(cv2.cvtColor(image, cv2.COLOR_RGB2YUV_I420))

    def _write_queued(self) -> None:
        """The writer thread: write the queued frames until close() queues the end. After an
        error it keeps taking frames (and drops them), so that a caller never waits on a full
        queue; the error is raised in the caller."""
        assert self._queue is not None
        while True:
            image = self._queue.get()
            if image is _END:
                return
            if self._error is None:
                try:
                    self._write(image)
                except BaseException as error:  # handed to the caller
                    error.add_note(f"(raised in the writer thread of {self.path})")
                    self._error = error

    def append(self, frame: NDArray[np.uint8]) -> None:
        """Add one (H, W, 3) uint8 RGB frame (copied: the caller may reuse its array). Raises the
        writer thread's error once it has had one."""
        if self._error is not None:
            self._error_raised = True
            raise self._error
        image = np.asarray(frame)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"VideoWriter: a frame must be (H, W, 3) uint8 RGB, got {image.shape} {image.dtype}")
        pad_h, pad_w = image.shape[0] % 2, image.shape[1] % 2
        size = (int(image.shape[0]) + pad_h, int(image.shape[1]) + pad_w)
        if self.size is not None and size != self.size:
            raise ValueError(f"VideoWriter {self.path.name}: frame of size {size}, the video's is {self.size}")
        if pad_h or pad_w:
            image = np.pad(image, ((0, pad_h), (0, pad_w), (0, 0)), constant_values=255)  # a new array
        elif self.queue_frames > 0:
            image = np.array(image, order="C", copy=True)  # the thread's own, whatever the caller does next
        if self.size is None:
            self.size = size
            self._open(*size)
        if self._queue is None:
            self._write(np.ascontiguousarray(image))
        else:
            self._queue.put(image)
        self.frames += 1

    def close(self) -> None:
        """Finish the file: wait for the queued frames to be written and for ffmpeg to write the
        last ones. Raises the writer thread's error, if it had one (the file is closed anyway)."""
        thread, self._thread = self._thread, None
        if thread is not None:
            assert self._queue is not None
            self._queue.put(_END)
            thread.join()
            self._queue = None
        pipe, self._pipe = self._pipe, None
        try:
            if pipe is not None:
                pipe.close()
        finally:
            if self._error is not None and not self._error_raised:
                self._error_raised = True
                raise self._error

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
