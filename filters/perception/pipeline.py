"""From a camera frame to the evidence the filter uses: one camera's image pipeline.

    frame ──► marker detector ──► marker pixel (or none)
          └─► background model ──► occupied pixels, robot removed, grown by a margin
                                   └─► CameraDetection(stamp = the frame's, foreground)

The foreground is grown by ``occlusion_margin_px`` (about the marker's image radius) because the
negative update asks whether a hypothetical robot's *marker centre* falls on an occupied pixel:
a marker whose centre is just outside a person's silhouette is still half hidden.

Before the background model is ready (it learns the camera's empty scene first), frames give
detections without occlusion information (``foreground=None``): the filter then treats the whole
view as unoccluded, which is what a robot that knows nothing of occluders must assume. Once it is
ready, the mask is deferred (a function the detection calls on first use): the background model
is frozen after learning, so the mask is a function of the frame alone, and it is computed only
when a negative update folds the frame in (the filter's update gate holds most of them back).

A marker cut by the image border is still reported (its centroid is biased by a few pixels, a
few centimetres on the floor — far better than calling it "not seen", which would remove belief
exactly where the robot is); its confidence is lower, and calibration skips such detections.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from filters.messages import CameraDetection, CameraFrame
from filters.perception.background import BackgroundConfig, BackgroundModel
from filters.perception.marker import MarkerDetection, MarkerDetector, MarkerDetectorConfig, check_image
from filters.perception.occlusion import occlusion_mask


@dataclass(frozen=True)
class PerceptionConfig:
    detector: MarkerDetectorConfig = field(default_factory=MarkerDetectorConfig)
    background: BackgroundConfig = field(default_factory=BackgroundConfig)
    occlusion_margin_px: int = 4

    def __post_init__(self) -> None:
        if int(self.occlusion_margin_px) != self.occlusion_margin_px or self.occlusion_margin_px < 0:
            raise ValueError(
                f"perception.occlusion_margin_px must be an integer >= 0, got {self.occlusion_margin_px!r}"
            )


class CameraPerception:
    """The robot's processing of one camera's frames."""

    def __init__(self, camera_id: str, image_shape: tuple[int, int], config: PerceptionConfig | None = None) -> None:
        self.camera_id = camera_id
        self.image_shape = (int(image_shape[0]), int(image_shape[1]))
        self.config = config or PerceptionConfig()
        self.detector = MarkerDetector(self.config.detector, self.image_shape)
        self.background = BackgroundModel(self.image_shape, self.config.background)

    def learn_background(self, image: np.ndarray) -> None:
        """Feed one frame of the empty scene (no people, no robot)."""
        self.background.learn(image)

    def process(self, frame: CameraFrame) -> CameraDetection:
        if frame.camera_id != self.camera_id:
            raise ValueError(f"camera {self.camera_id!r}: got a frame of camera {frame.camera_id!r}")
        check_image(frame.image, self.image_shape, f"camera {self.camera_id!r} frame at t={frame.stamp}")
        marker = self.detector.detect(frame.image)
        foreground = None
        if self.background.ready:
            foreground = functools.partial(self._occupied, frame.image, marker)
        pixel = None if marker is None else np.asarray(marker.pixel, dtype=np.float64)
        confidence = 0.0 if marker is None else float(marker.confidence)
        return CameraDetection(self.camera_id, frame.stamp, frame.arrival_stamp, pixel, confidence, foreground)

    def _occupied(self, image: np.ndarray, marker: MarkerDetection | None) -> np.ndarray:
        """The frame's occupied pixels, the robot's own blob removed, grown by the margin."""
        mask = occlusion_mask(self.background.foreground(image, marker), self.config.occlusion_margin_px)
        mask.flags.writeable = False
        return mask
