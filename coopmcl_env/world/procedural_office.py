"""Procedurally generated offices: a corridor with rooms on both sides, drawn from a seed.

For training and evaluating beyond the built-in office: ``config={"map": "procedural-office-7"}``
gives office number 7 (any non-negative integer), generated on first use into the user cache
(``~/.cache/coopmcl/procedural/v<generator version>``) as ``map_server`` files, so that everything that reads a map —
the scenario generator, which places cameras, places and a walker on it, and the robot's
self-calibration, cached by the map's content — treats it like any other map.

Layout, every measure drawn from the seed's generator::

    +------+--------+-----+---------+      north rooms, 2.8–4.6 m wide, 3.2–4.5 m deep
    |  N1  d  N2    | N3  |   N4    |      (d: a door between two rooms, some of the time)
    +--d---+----d---+--d--+----d----+
    |             corridor 1.6–2.4 m   |   one door (0.9–1.2 m) per room
    +----d-+---d----+--d---+--d-----+
    |  S1  |  S2    |  S3  |   S4   |      south rooms, their own widths
    +------+--------+------+--------+

Rooms hold desks and cabinets against their back and side walls, clear of the door's approach;
half of the sides repeat one room width (all but the last room, which fills the side), so that
rooms look alike to the laser (the built-in office's twin-room problem, in new places). A layout
whose free floor is not one piece for the robot (0.25 m radius) is drawn again.

Those rooms' furniture still tells them apart, so these floors are easy. The hard ones are
``procedural-office-twins-<seed>`` (:data:`TWIN_SHAPE`): on each side one furnished room is
repeated, door and furniture alike.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from coopmcl_env.assets import PROCEDURAL_PREFIX
from filters.cache import cached_folder, user_cache_dir
from filters.maps import OccupancyGrid, save_map

from .office import Rect, rasterise

#: Map names that :func:`coopmcl_env.assets.map_path` resolves to a generated office.
NAME_PATTERN = re.compile(rf"^{re.escape(PROCEDURAL_PREFIX)}(twins-)?(\d+)$")
RESOLUTION = 0.05
OUTER_WALL = 0.15
INNER_WALL = 0.10
ROBOT_CLEARANCE = 0.25  # m: the free floor must be connected for a disc of this radius
#: Bump when the generator changes, so that cached maps of an older generator are not reused.
GENERATOR_VERSION = 1


@dataclass(frozen=True)
class OfficeShape:
    """The ranges a procedural office's measures are drawn from (metres)."""

    rooms_per_side: tuple[int, int] = (3, 5)
    room_width: tuple[float, float] = (2.8, 4.6)
    room_depth: tuple[float, float] = (3.2, 4.5)
    corridor_width: tuple[float, float] = (1.6, 2.4)
    door_width: tuple[float, float] = (0.9, 1.2)
    furniture_per_room: tuple[int, int] = (0, 3)
    twin_rooms: float = 0.5  # probability that a side repeats one room width
    connecting_door: float = 0.3  # probability of a door between neighbouring rooms
    #: Rooms of one width on a side are one room repeated: the same door and furniture.
    identical_rooms: bool = False


#: The hard floors, ``procedural-office-twins-<seed>``: every side is one furnished room repeated
#: (its last room fills the side's remaining length, and so differs), with no doors between rooms.
#: The laser cannot tell the rooms of a side apart: the built-in office's twin-room problem, a
#: corridor long. Leaving a room, the corridor's ends, the odd room and the cameras tell them apart.
TWIN_SHAPE = OfficeShape(twin_rooms=1.0, connecting_door=0.0, identical_rooms=True, furniture_per_room=(1, 3))
#: The shape each name form stands for: ``procedural-office-<seed>`` and ``procedural-office-twins-<seed>``.
SHAPES: dict[str, OfficeShape] = {"": OfficeShape(), "twins-": TWIN_SHAPE}


@dataclass(frozen=True)
class OfficePlan:
    """One drawn office: its obstacles as rectangles (x0, y0, x1, y1), its size and its rooms' widths
    (south side, north side; metres)."""

    rects: list[Rect]
    width: float
    height: float
    room_widths: tuple[tuple[float, ...], tuple[float, ...]]


def office_plan(rng: np.random.Generator, shape: OfficeShape = OfficeShape()) -> OfficePlan:
    """Draw one office's plan from ``rng``."""
    corridor = rng.uniform(*shape.corridor_width)
    depth_south, depth_north = rng.uniform(*shape.room_depth, size=2)
    n_rooms = int(rng.integers(shape.rooms_per_side[0], shape.rooms_per_side[1] + 1))
    widths = [_room_widths(rng, n_rooms, shape) for _ in range(2)]
    # Both sides span the same length: the shorter side's last room takes up the difference.
    length = max(sum(w) for w in widths)
    for w in widths:
        w[-1] += length - sum(w)
    width = length + 2 * OUTER_WALL + (n_rooms - 1) * INNER_WALL
    corridor_y0 = OUTER_WALL + depth_south + INNER_WALL
    corridor_y1 = corridor_y0 + corridor
    height = corridor_y1 + INNER_WALL + depth_north + OUTER_WALL
    walls: list[Rect] = [
        (0.0, 0.0, width, OUTER_WALL),
        (0.0, height - OUTER_WALL, width, height),
        (0.0, 0.0, OUTER_WALL, height),
        (width - OUTER_WALL, 0.0, width, height),
    ]
    sides = (  # room widths, the rooms' floor from y0 to y1, the corridor wall's south face, door on top
        (widths[0], OUTER_WALL, corridor_y0 - INNER_WALL, corridor_y0 - INNER_WALL, True),
        (widths[1], corridor_y1 + INNER_WALL, height - OUTER_WALL, corridor_y1, False),
    )
    for room_widths, y0, y1, door_wall_y, door_on_top in sides:
        x = OUTER_WALL
        door_spans = []
        template: tuple[float, float, list[Rect]] | None = None  # door offset, width, furniture (room frame)
        for i, w in enumerate(room_widths):
            if template is not None and w == room_widths[0]:
                offset, door, furniture = template[0], template[1], [_shift(r, x) for r in template[2]]
                door_x = x + offset
            else:
                door = rng.uniform(*shape.door_width)
                door_x = x + rng.uniform(0.3, max(0.3, w - door - 0.3))
                furniture = _furniture(rng, (x, y0, x + w, y1), (door_x, door_x + door), door_on_top, shape)
                if shape.identical_rooms and i == 0:
                    template = (door_x - x, door, [_shift(r, -x) for r in furniture])
            door_spans.append((door_x, door_x + door))
            walls += furniture
            x += w
            if i < len(room_widths) - 1:  # the partition to the next room, perhaps with a door
                if rng.random() < shape.connecting_door:
                    gap = rng.uniform(*shape.door_width)
                    g0 = y0 + rng.uniform(0.3, (y1 - y0) - gap - 0.3)
                    walls += [(x, y0, x + INNER_WALL, g0), (x, g0 + gap, x + INNER_WALL, y1)]
                else:
                    walls.append((x, y0, x + INNER_WALL, y1))
                x += INNER_WALL
        # the corridor wall of this side, broken by the doors
        start = OUTER_WALL
        for d0, d1 in door_spans:
            walls.append((start, door_wall_y, d0, door_wall_y + INNER_WALL))
            start = d1
        walls.append((start, door_wall_y, width - OUTER_WALL, door_wall_y + INNER_WALL))
    return OfficePlan(walls, width, height, (tuple(widths[0]), tuple(widths[1])))


def _shift(rect: Rect, dx: float) -> Rect:
    return (rect[0] + dx, rect[1], rect[2] + dx, rect[3])


def _room_widths(rng: np.random.Generator, n: int, shape: OfficeShape) -> list[float]:
    if rng.random() < shape.twin_rooms:
        return [float(rng.uniform(*shape.room_width))] * n
    return [float(v) for v in rng.uniform(*shape.room_width, size=n)]


def _furniture(
    rng: np.random.Generator, room: Rect, door: tuple[float, float], door_on_top: bool, shape: OfficeShape
) -> list[Rect]:
    """Desks and cabinets against a room's walls, none within 1.2 m of the door's opening."""
    x0, y0, x1, y1 = room
    out: list[Rect] = []
    for _ in range(int(rng.integers(shape.furniture_per_room[0], shape.furniture_per_room[1] + 1))):
        long_side, short_side = rng.uniform(1.0, 1.6), rng.uniform(0.5, 0.8)
        along_x = rng.random() < 0.5
        w, h = (long_side, short_side) if along_x else (short_side, long_side)
        if w > (x1 - x0) - 0.2 or h > (y1 - y0) - 0.2:
            continue
        wall = int(rng.integers(3))  # 0: the back wall, 1: the west wall, 2: the east wall
        if wall == 0:
            fx, fy = rng.uniform(x0, x1 - w), (y0 if door_on_top else y1 - h)
        elif wall == 1:
            fx, fy = x0, rng.uniform(y0, y1 - h)
        else:
            fx, fy = x1 - w, rng.uniform(y0, y1 - h)
        rect = (fx, fy, fx + w, fy + h)
        if door_on_top:
            approach = (door[0] - 0.3, y1 - 1.2, door[1] + 0.3, y1)
        else:
            approach = (door[0] - 0.3, y0, door[1] + 0.3, y0 + 1.2)
        if not _overlap(rect, approach) and not any(_overlap(rect, other, 0.6) for other in out):
            out.append(rect)
    return out


def _overlap(a: Rect, b: Rect, margin: float = 0.0) -> bool:
    return a[0] < b[2] + margin and b[0] < a[2] + margin and a[1] < b[3] + margin and b[1] < a[3] + margin


def generate_office(seed: int, shape: OfficeShape = OfficeShape(), name: str | None = None) -> OccupancyGrid:
    """Office number ``seed`` (an integer >= 0) of ``shape``: the same seed gives the same map, cell
    for cell. ``name`` names the grid (default ``procedural-office-<seed>``)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"procedural office: seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng([GENERATOR_VERSION, int(seed)])
    for _ in range(50):
        plan = office_plan(rng, shape)
        grid = rasterise(plan.rects, plan.width, plan.height, RESOLUTION, name or f"{PROCEDURAL_PREFIX}{seed}")
        if _connected(grid):
            return grid
    raise RuntimeError(f"procedural office {seed}: no connected layout in 50 draws (shape {shape})")


def _connected(grid: OccupancyGrid) -> bool:
    """Whether the floor a robot of ROBOT_CLEARANCE can stand on is one 8-connected piece."""
    import cv2

    drivable = (grid.distance >= ROBOT_CLEARANCE).astype(np.uint8)
    n_labels, _ = cv2.connectedComponents(drivable, connectivity=8)
    return n_labels == 2  # the background and one piece of floor


def procedural_map_path(name: str, cache_dir: str | Path | None = None) -> Path:
    """The map_server YAML of the office ``procedural-office-<seed>`` (or
    ``procedural-office-twins-<seed>``, :data:`TWIN_SHAPE`), generated on first use.

    Written into ``cache_dir`` (default: the user cache, ``…/coopmcl/procedural/v<version>``,
    which ``COOPMCL_CACHE_DIR`` moves) with a checksum manifest
    (:func:`filters.cache.cached_folder`): a damaged or edited map is generated again, with a
    warning naming the file, and two processes asking at once generate it once.
    """
    match = NAME_PATTERN.match(name)
    if match is None:
        raise ValueError(
            f"map {name!r}: a procedural office is named '{PROCEDURAL_PREFIX}<seed>' "
            f"or '{PROCEDURAL_PREFIX}twins-<seed>'"
        )
    if cache_dir is None:
        cache_dir = user_cache_dir() / "procedural" / f"v{GENERATOR_VERSION}"
    shape = SHAPES[match.group(1) or ""]

    def generate(staging: Path) -> None:
        save_map(generate_office(int(match.group(2)), shape, name), staging / f"{name}.yaml")

    folder = cached_folder(Path(cache_dir) / name, f"{name} generator v{GENERATOR_VERSION}", generate)
    return folder / f"{name}.yaml"
