"""Moved to :mod:`filters.visibility` (the robot's side uses it with its calibrated cameras)."""

from filters.visibility import line_of_sight, visible_floor_mask

__all__ = ["line_of_sight", "visible_floor_mask"]
