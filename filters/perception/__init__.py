"""What the robot does with camera images: find its marker, find where people block the view."""

from filters.perception.background import BackgroundConfig, BackgroundModel
from filters.perception.marker import MarkerDetection, MarkerDetector, MarkerDetectorConfig, check_image

__all__ = [
    "BackgroundConfig",
    "BackgroundModel",
    "MarkerDetection",
    "MarkerDetector",
    "MarkerDetectorConfig",
    "check_image",
]
