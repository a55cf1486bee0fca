"""The built-in office: the floor the paper's experiments run on, generated deterministically.

Run ``python -m coopmcl_env.world.office`` to regenerate the shipped files
(``coopmcl_env/data/maps/office/office.{yaml,pgm}`` and ``office.scenario.yaml``).

Layout (25 m × 12 m, 0.05 m cells, map origin at the south-west corner, walls 0.1 m inside and
0.15 m outside)::

    y=12 +---------+---------+---------+---------+-------------------+
         |   N1    |   N2    |   N3    |   N4    |        hall       |
         | cabinet |         |         |         |   pillar   nook   |
    y=7  +-d-------+-d-------+-d-------+-d-------+                   |
         |  A        corridor (2 m)   B                door  C       |
    y=5  +-------d-+-------d-+-------d-+-------d-+                   |
         |   S1    |   S2    |   S3    |   S4    |         desk      |
    y=0  +---------+---------+---------+---------+-------------------+
         x=0                                   x=16.9               x=25

Why it looks like this: the west block (corridor and the eight rooms) is exactly symmetric under
a half turn about the corridor's centre — identical rooms, doors in rotated positions, a wall
closing each end of the corridor — so a laser-only robot in the corridor cannot tell a pose from its rotated twin
(and, early on, from poses a room further along). Only features away from the block break the
tie: the door in the corridor's east end wall (the west end has none) into the hall, with its
pillar, desk and partition nook, and a cabinet in room N1. Driving A → B → C at 0.3 m/s the
laser first sees the east door about 23 s after A, whereas camera 1 sees the robot after about
16 s — the paper's situation, where the cameras resolve what the laser alone cannot for a while.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from filters.camera_model import TsaiIntrinsics
from filters.maps import FREE, OCCUPIED, OccupancyGrid, save_map

from .camera import CameraSpec
from .people import PersonSpec
from .scenario import Occluder, Scenario, save_scenario

OFFICE_DIR = Path(__file__).resolve().parents[1] / "data" / "maps" / "office"
OFFICE_MAP_PATH = OFFICE_DIR / "office.yaml"
OFFICE_SCENARIO_PATH = OFFICE_DIR / "office.scenario.yaml"

RESOLUTION = 0.05
WIDTH_M = 25.0
HEIGHT_M = 12.0
OUTER_WALL = 0.15
INNER_WALL = 0.10
CORRIDOR_Y = (5.0, 7.0)
ROOM_COUNT_PER_SIDE = 4
ROOM_PITCH = 4.2  # room width plus one inner wall
DOOR_WIDTH = 1.1
SOUTH_DOOR_OFFSET = 2.5  # from a south room's west inner face to its door's west jamb
HALL_DOOR_WIDTH = 1.2

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1 in metres


def _west_block_walls() -> list[Rect]:
    """Walls of the corridor block's south half; the north half is their half-turn image."""
    walls: list[Rect] = []
    corridor_south = CORRIDOR_Y[0]
    # the corridor's south wall, with one door per south room
    x = OUTER_WALL
    for room in range(ROOM_COUNT_PER_SIDE):
        room_west = OUTER_WALL + room * ROOM_PITCH
        door_west = room_west + SOUTH_DOOR_OFFSET
        walls.append((x, corridor_south - INNER_WALL, door_west, corridor_south))
        x = door_west + DOOR_WIDTH
    walls.append((x, corridor_south - INNER_WALL, _block_east(), corridor_south))
    # partitions between south rooms, and the block's east wall's south part
    for room in range(1, ROOM_COUNT_PER_SIDE):
        wall_west = OUTER_WALL + room * ROOM_PITCH - INNER_WALL
        walls.append((wall_west, OUTER_WALL, wall_west + INNER_WALL, corridor_south))
    return walls


def _block_east() -> float:
    """x of the west face of the wall between the corridor block and the hall."""
    return OUTER_WALL + ROOM_COUNT_PER_SIDE * ROOM_PITCH - INNER_WALL


def _half_turn(rect: Rect) -> Rect:
    """The rectangle rotated by 180° about the corridor block's centre."""
    cx = (OUTER_WALL + _block_east()) / 2.0
    cy = (CORRIDOR_Y[0] + CORRIDOR_Y[1]) / 2.0
    x0, y0, x1, y1 = rect
    return (2 * cx - x1, 2 * cy - y1, 2 * cx - x0, 2 * cy - y0)


def office_rectangles() -> list[Rect]:
    """Every obstacle of the office as an axis-aligned rectangle (x0, y0, x1, y1) in metres."""
    walls: list[Rect] = [
        (0.0, 0.0, WIDTH_M, OUTER_WALL),
        (0.0, HEIGHT_M - OUTER_WALL, WIDTH_M, HEIGHT_M),
        (0.0, 0.0, OUTER_WALL, HEIGHT_M),
        (WIDTH_M - OUTER_WALL, 0.0, WIDTH_M, HEIGHT_M),
    ]
    south = _west_block_walls()
    walls += south + [_half_turn(r) for r in south]
    # the wall between the block and the hall, with the door at the corridor's east end
    east = _block_east()
    door_y0 = (CORRIDOR_Y[0] + CORRIDOR_Y[1] - HALL_DOOR_WIDTH) / 2.0
    walls.append((east, OUTER_WALL, east + INNER_WALL, door_y0))
    walls.append((east, door_y0 + HALL_DOOR_WIDTH, east + INNER_WALL, HEIGHT_M - OUTER_WALL))
    # the distinguishing features
    walls += [
        (0.9, 11.15, 2.7, 11.85),  # a cabinet against N1's back wall
        (19.75, 9.25, 20.25, 9.75),  # the hall's pillar
        (20.5, 1.9, 22.5, 2.7),  # a desk in the hall
        (22.6, 8.8, WIDTH_M - OUTER_WALL, 8.9),  # a partition making a nook in the hall's NE corner
    ]
    return walls


def rasterise(rects: list[Rect], width_m: float, height_m: float, resolution: float, name: str) -> OccupancyGrid:
    """A grid of ``width_m`` × ``height_m`` (origin at its south-west corner): a cell is occupied
    when its centre lies inside one of the rectangles."""
    rows, cols = round(height_m / resolution), round(width_m / resolution)
    data = np.full((rows, cols), FREE, dtype=np.int8)
    xs = (np.arange(cols) + 0.5) * resolution
    ys = (np.arange(rows) + 0.5) * resolution
    for x0, y0, x1, y1 in rects:
        in_x = (xs > x0) & (xs < x1)
        in_y = (ys > y0) & (ys < y1)
        data[np.ix_(in_y, in_x)] = OCCUPIED
    return OccupancyGrid(data=data, resolution=resolution, origin=(0.0, 0.0), name=name)


def build_office_grid() -> OccupancyGrid:
    """The built-in office's grid (:func:`office_rectangles`, rasterised)."""
    return rasterise(office_rectangles(), WIDTH_M, HEIGHT_M, RESOLUTION, "office")


def office_intrinsics(cx: float, cy: float) -> TsaiIntrinsics:
    """The office cameras' 320×240 intrinsics; only the principal point differs between them."""
    return TsaiIntrinsics(f=3.0, kappa1=5.0e-3, cx=cx, cy=cy, sx=1.0, ncx=320.0, nfx=320.0, dx=0.01, dy=0.01)


def office_camera(
    camera_id: str, position: tuple[float, float, float], yaw_deg: float, pitch_deg: float, cx: float, cy: float
) -> CameraSpec:
    """A wall camera of the office's kind (the paper corridor's too): level (no roll), 10 frames
    a second with 0.1 s latency, the office intrinsics; they differ in pose and principal point."""
    return CameraSpec(
        id=camera_id,
        position=position,
        yaw=math.radians(yaw_deg),
        pitch=math.radians(pitch_deg),
        roll=0.0,
        intrinsics=office_intrinsics(cx, cy),
        rate_hz=10.0,
        latency_s=0.1,
    )


def office_scenario(grid: OccupancyGrid, map_path: Path) -> Scenario:
    """Places, the paper's path, the two cameras, walkers and the occluder of experiment 4.3."""
    corridor_y = (CORRIDOR_Y[0] + CORRIDOR_Y[1]) / 2.0
    places = {
        "A": (2.0, corridor_y, 0.0),
        "B": (8.0, corridor_y, 0.0),
        "C": (19.5, corridor_y, 0.0),
    }
    cameras = (
        # camera 1: on the corridor's north wall, looking east and down along the corridor past B
        office_camera("cam1", (6.15, CORRIDOR_Y[1] - 0.02, 2.8), yaw_deg=-20.0, pitch_deg=50.0, cx=162.3, cy=118.7),
        # camera 2: on the south face of the hall's nook partition, looking south-west at the
        # floor between the hall door and C
        office_camera("cam2", (23.3, 8.78, 2.7), yaw_deg=-155.0, pitch_deg=45.0, cx=158.1, cy=121.4),
    )
    people = (
        # along the corridor's south side, clear of the robot on the centre line
        PersonSpec(
            route=((0.8, 5.4), (16.3, 5.4)),
            speed=0.8,
            radius=0.2,
            height=1.75,
            mode="pingpong",
            start_offset=3.0,
            pause_s=2.0,
            colour=(60, 40, 170),
        ),
        # round the pillar in the hall's north half
        PersonSpec(
            route=((18.0, 8.2), (22.0, 8.2), (22.0, 10.9), (18.0, 10.9)),
            speed=0.6,
            radius=0.22,
            height=1.7,
            mode="loop",
            start_offset=0.0,
            pause_s=0.0,
            colour=(150, 90, 30),
        ),
        # round the desk in the hall's south half
        PersonSpec(
            route=((18.0, 4.0), (24.0, 4.0), (24.0, 1.0), (18.0, 1.0)),
            speed=0.7,
            radius=0.2,
            height=1.8,
            mode="loop",
            start_offset=5.0,
            pause_s=1.0,
            colour=(40, 140, 60),
        ),
    )
    occluders = (
        # experiment 4.3: a person standing in camera 1's view, beyond B, beside the robot's lane
        Occluder(
            id="person_in_cam1", camera="cam1", position=(9.3, 6.6), radius=0.22, height=1.75, colour=(30, 30, 200)
        ),
    )
    return Scenario(
        map_path=map_path.resolve(),
        grid=grid,
        name="office",
        description="The built-in office of coopmcl: the paper's experiments (Section 4) run on it.",
        places=places,
        paths={"paper": ("A", "B", "C")},
        cameras=cameras,
        people=people,
        occluders=occluders,
    )


SCENARIO_HEADER = """\
# The built-in office's scenario (generated by `python -m coopmcl_env.world.office`; edit the
# generator, not this file). Keys are documented at the top of coopmcl_env/world/scenario.py.
# Units: metres, degrees, seconds, Hz; colours are BGR 0..255.
"""


def write_office(directory: Path = OFFICE_DIR) -> tuple[Path, Path]:
    """Write ``office.yaml``/``office.pgm`` and ``office.scenario.yaml`` into ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    grid = build_office_grid()
    map_path = save_map(grid, directory / "office.yaml")
    scenario_path = save_scenario(office_scenario(grid, map_path), directory / "office.scenario.yaml", SCENARIO_HEADER)
    return map_path, scenario_path


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Regenerate the built-in office's map and scenario files.")
    parser.add_argument("--out", type=Path, default=OFFICE_DIR, help="output folder (default: the package's)")
    args = parser.parse_args(argv)
    for path in write_office(args.out):
        print(path)


if __name__ == "__main__":
    main()
