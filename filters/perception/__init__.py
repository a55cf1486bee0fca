"""What the robot does with camera images: find its marker, find where people block the view,
and turn the blocked pixels into the floor a negative detection must not use."""

from filters.perception.background import LIGHTING_MODES, BackgroundConfig, BackgroundModel, RobotShape
from filters.perception.marker import MarkerDetection, MarkerDetector, MarkerDetectorConfig, check_image
from filters.perception.occlusion import (
    FloorProjection,
    ProjectsPoints,
    floor_projection,
    occluded,
    occluded_floor_region,
    occlusion_mask,
)
from filters.perception.pipeline import CameraPerception, PerceptionConfig

__all__ = [
    "LIGHTING_MODES",
    "BackgroundConfig",
    "BackgroundModel",
    "CameraPerception",
    "FloorProjection",
    "MarkerDetection",
    "MarkerDetector",
    "MarkerDetectorConfig",
    "PerceptionConfig",
    "ProjectsPoints",
    "RobotShape",
    "check_image",
    "floor_projection",
    "occluded",
    "occluded_floor_region",
    "occlusion_mask",
]
