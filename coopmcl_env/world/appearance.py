"""How the simulated world looks to an environmental camera: colours (OpenCV BGR) and sizes.

One place for these, so the renderer and the simulator's users agree on sizes (the marker's
height is what the robot adds to its floor position when it calibrates a camera). The robot's
detector (``filters/``) cannot import this module; it carries its own nominal marker hue — the
colour its team glued on (hue 150 in OpenCV's HSV) — as a real robot would.

Palette rules that keep the marker the only strongly magenta thing in a scene:

* the marker is saturated magenta (hue ≈ 150 in OpenCV's 0–180 HSV scale);
* walls, floor and robot body are low-saturation greys and beiges;
* shirts may be saturated, but not magenta, pink, purple or violet
  (:func:`coopmcl_env.world.people.is_marker_like` says which colours a scenario must refuse).
"""

from __future__ import annotations

from dataclasses import dataclass

from coopmcl_env.world.people import PALETTE_BGR as PEOPLE_PALETTE_BGR
from filters.validation import check_positive

BGR = tuple[int, int, int]


def _check_bgr(where: str, colour: BGR) -> None:
    if len(colour) != 3 or any(not (0 <= int(c) <= 255) or int(c) != c for c in colour):
        raise ValueError(f"{where} must be three integers in 0..255, got {colour!r}")


# ---------------------------------------------------------------------------- the marker
MARKER_BGR: BGR = (255, 0, 255)
"""Saturated magenta, rare in offices, far in hue from skin, wood, walls and the shirt palette."""


@dataclass(frozen=True)
class RobotAppearance:
    """The robot as the cameras see it: a dark upright cylinder with a flat, round, coloured
    marker centred on its top, so that the marker's image does not depend on the heading.

    ``marker_height`` is the height of the marker's centre above the floor: the robot pairs a
    detected marker pixel with its own (x, y) at this height when it calibrates a camera.
    """

    body_radius: float = 0.25
    body_height: float = 0.36
    marker_radius: float = 0.10
    body_bgr: BGR = (48, 46, 44)
    top_bgr: BGR = (62, 60, 58)
    bumper_bgr: BGR = (105, 105, 105)
    marker_bgr: BGR = MARKER_BGR

    def __post_init__(self) -> None:
        check_positive(self, ("body_radius", "body_height", "marker_radius"))
        if self.marker_radius > self.body_radius:
            raise ValueError(
                f"robot appearance: marker_radius ({self.marker_radius}) must not exceed body_radius "
                f"({self.body_radius})"
            )
        for name in ("body_bgr", "top_bgr", "bumper_bgr", "marker_bgr"):
            _check_bgr(f"robot appearance: {name}", getattr(self, name))

    @property
    def marker_height(self) -> float:
        return self.body_height


DEFAULT_ROBOT = RobotAppearance()

# ---------------------------------------------------------------------------- people
PERSON_RADIUS = 0.22
"""Default torso radius (m) of a person as an upright cylinder (``PersonSpec``'s default, which
the laser and the robot meet); per-person values are passed to :meth:`SimCamera.render`."""
PERSON_HEIGHT = 1.75

# Proportions of a standing person, as fractions of the height (legs, torso, head) and of the
# torso radius (legs); rough anthropometry, enough for silhouettes and background subtraction.
PERSON_LEG_TOP = 0.47
PERSON_LEG_RADIUS = 0.62
PERSON_HEAD_RADIUS = 0.065
PERSON_NECK_GAP = 0.02

SHIRT_PALETTE: tuple[BGR, ...] = PEOPLE_PALETTE_BGR
"""Default shirts, the people module's palette (one list for the whole project); every entry
keeps well away from the marker's magenta (``people.is_marker_like`` is False for each)."""

TROUSERS_PALETTE: tuple[BGR, ...] = ((70, 40, 25), (40, 40, 40), (95, 95, 90), (120, 80, 50), (50, 70, 80))
SKIN_PALETTE: tuple[BGR, ...] = ((140, 170, 220), (100, 135, 190), (70, 100, 150), (45, 70, 110))
HAIR_PALETTE: tuple[BGR, ...] = ((25, 25, 30), (30, 50, 80), (60, 100, 150), (140, 140, 145))


# ---------------------------------------------------------------------------- static scene
FLOOR_TILE_SIZE = 0.50
"""Floor tiles (m): a visible grid of joints gives background subtraction real texture."""
FLOOR_JOINT_WIDTH = 0.012
FLOOR_TILE_BGR: tuple[BGR, ...] = ((150, 162, 170), (138, 150, 160), (160, 168, 172), (128, 140, 152))
FLOOR_JOINT_BGR: BGR = (95, 100, 108)
WALL_BGR: BGR = (196, 206, 214)
"""Off-white, slightly warm walls."""
WALL_BASEBOARD_BGR: BGR = (70, 78, 88)
WALL_BASEBOARD_HEIGHT = 0.10
WALL_TOP_BGR: BGR = (150, 155, 160)
DOOR_FRAME_BGR: BGR = (70, 95, 125)
"""Darker strip where a wall ends (door jambs, outer corners): vertical edges in the image."""
DOOR_FRAME_WIDTH = 0.06
CEILING_BGR: BGR = (222, 224, 226)
SKY_BGR: BGR = (0, 0, 0)
"""What a ray that hits nothing sees (only possible for a camera above open-topped walls)."""

# Light: mostly from above, a little sideways so wall faces of different orientation differ.
LIGHT_DIRECTION = (0.35, 0.22, 0.91)
AMBIENT = 0.45

