"""A floor laid out like the paper's experimental setup (its Figure 5a): a corridor section, two
wall cameras, the path A → B → C.

What the paper gives: a Pioneer 3-DX with a laser localizes globally with 400 particles on "a
part of the occupancy grid map"; two cameras are fixed on the wall and their views cover much of
that part; the robot is driven from A past B, where camera 1 detects it 14–16 s after the start,
to C in camera 2's view; with negative information "the particles existing in the visibility
area of two cameras are disappeared" and the robot is localized after about five seconds. What
is assumed here (the paper gives no measures): the part is one straight, closed corridor 18 m
long and 2.2 m wide with door recesses in its walls; the recesses are laid out symmetric under a
half turn about the corridor's centre, so that the laser alone cannot tell a pose from its
rotated twin at the other end (a repetitive corridor, the ambiguity the cameras resolve);
camera 1 hangs on the north wall looking east along the corridor past B (as the built-in
office's camera 1), camera 2 on the east end wall looking back west over C and the corridor's
east end; A lies 6 m west of B, which at 0.3 m/s brings the robot into camera 1's view after
about 15 s.

Layout (0.05 m cells, origin at the south-west corner)::

    y=3.2 +-----------------------------------------------------------+
          |########|rec|################|rec|#################|rec|###|
    y=2.7 |      cam1 ↘                                              |
          |  A             B                         C        cam2 ← |
    y=0.5 |###|rec|###############|rec|#################|rec|########|
    y=0   +-----------------------------------------------------------+
          x=0                                                       x=18

The map and its scenario are written on first use into the user cache
(``…/coopmcl/paper-corridor/v<version>``) as ``map_server`` and scenario files, so that the jobs
read them like any other floor.
"""

from __future__ import annotations

from pathlib import Path

from filters.cache import cached_folder, user_cache_dir
from filters.maps import OccupancyGrid, save_map

from .office import Rect, office_camera, rasterise
from .scenario import Scenario, save_scenario

NAME = "paper-corridor"
#: Bump when the layout changes, so that cached files of an older one are not reused.
VERSION = 1
RESOLUTION = 0.05
LENGTH_M = 18.0
HEIGHT_M = 3.2
OUTER_WALL = 0.15
#: The corridor's clear floor between its side walls (y), recesses aside.
CORRIDOR_Y = (0.5, 2.7)
RECESS_WIDTH = 1.2
#: West jambs of the recesses in the south wall; the north wall's are their half-turn images.
SOUTH_RECESSES_X = (2.5, 8.0, 13.5)


def _half_turn(rect: Rect) -> Rect:
    x0, y0, x1, y1 = rect
    return (LENGTH_M - x1, HEIGHT_M - y1, LENGTH_M - x0, HEIGHT_M - y0)


def corridor_rectangles() -> list[Rect]:
    """Every obstacle of the corridor as an axis-aligned rectangle (x0, y0, x1, y1) in metres."""
    south: list[Rect] = [(0.0, 0.0, LENGTH_M, OUTER_WALL)]
    x = 0.0
    for jamb in SOUTH_RECESSES_X:  # the south wall's thickness, broken by the recesses
        south.append((x, OUTER_WALL, jamb, CORRIDOR_Y[0]))
        x = jamb + RECESS_WIDTH
    south.append((x, OUTER_WALL, LENGTH_M, CORRIDOR_Y[0]))
    ends: list[Rect] = [(0.0, 0.0, OUTER_WALL, HEIGHT_M), (LENGTH_M - OUTER_WALL, 0.0, LENGTH_M, HEIGHT_M)]
    return south + [_half_turn(r) for r in south] + ends


def build_corridor_grid() -> OccupancyGrid:
    return rasterise(corridor_rectangles(), LENGTH_M, HEIGHT_M, RESOLUTION, NAME)


def corridor_scenario(grid: OccupancyGrid, map_path: Path) -> Scenario:
    """Places A, B, C on the corridor's centre line, the path A → B → C and the two cameras."""
    centre_y = (CORRIDOR_Y[0] + CORRIDOR_Y[1]) / 2.0
    places = {"A": (2.0, centre_y, 0.0), "B": (8.0, centre_y, 0.0), "C": (14.5, centre_y, 0.0)}
    cameras = (
        # camera 1: on the north wall, looking east and down along the corridor past B
        office_camera("cam1", (6.15, CORRIDOR_Y[1] - 0.02, 2.8), yaw_deg=-20.0, pitch_deg=50.0, cx=162.3, cy=118.7),
        # camera 2: on the east end wall, looking west and down over C
        office_camera("cam2", (LENGTH_M - OUTER_WALL - 0.02, centre_y, 2.8), yaw_deg=180.0, pitch_deg=45.0,
                      cx=158.1, cy=121.4),
    )
    return Scenario(
        map_path=map_path.resolve(),
        grid=grid,
        name=NAME,
        description="A corridor section laid out like the paper's setup (its Figure 5a); see "
        "coopmcl_env/world/paper_corridor.py for what is inferred and what is assumed.",
        places=places,
        paths={"paper": ("A", "B", "C")},
        cameras=cameras,
    )


def corridor_scenario_path(cache_dir: str | Path | None = None) -> Path:
    """The corridor's scenario YAML (beside its map), written on first use into ``cache_dir``
    (default: the user cache, which ``COOPMCL_CACHE_DIR`` moves) with a checksum manifest
    (:func:`filters.cache.cached_folder`): damaged or edited files are written again, with a
    warning naming the file, and two processes asking at once write them once."""
    if cache_dir is None:
        cache_dir = user_cache_dir() / NAME / f"v{VERSION}"

    def generate(staging: Path) -> None:
        grid = build_corridor_grid()
        map_path = save_map(grid, staging / f"{NAME}.yaml")
        # the scenario names its map relative to itself, so the folder can be renamed
        save_scenario(corridor_scenario(grid, map_path), staging / f"{NAME}.scenario.yaml")

    folder = cached_folder(Path(cache_dir), f"{NAME} v{VERSION}", generate)
    return folder / f"{NAME}.scenario.yaml"
