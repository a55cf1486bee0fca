"""Scenarios: a map plus what stands in it — named places, paths, cameras, people, occluders.

Scenarios are data: a small YAML file beside the map (``<map stem>.scenario.yaml``). A map that
comes without one still works: :func:`scenario_for_map` then places cameras on walls overlooking
free floor and picks places A, B, C, all deterministically from a seed.

The YAML format (every key; units: metres, degrees, seconds, Hz; colours BGR 0..255)::

    map: office.yaml              # required: the map_server YAML, relative to this file
    name: office                  # optional: a label
    description: "..."            # optional: free text
    places:                       # required: name -> pose in the map frame
      A: {x: 2.0, y: 6.0, theta_deg: 0.0}   # theta_deg optional (0)
    paths:                        # optional: name -> list of place names or [x, y] waypoints,
      paper: [A, B, C]            #   driven as straight segments
    cameras:                      # optional: wall-mounted cameras (the simulator's truth)
      - id: cam1                  #   unique name
        position: [6.15, 6.98, 2.8]  # optical centre [x, y, z] on the wall; z is the mount height
        yaw_deg: -20.0            #   heading of the optical axis (counter-clockwise from +x)
        pitch_deg: 50.0           #   tilt below the horizontal
        roll_deg: 0.0             #   optional (0): roll about the optical axis
        rate_hz: 10.0             #   optional (10): frame rate (> 0)
        latency_s: 0.1            #   optional (0.1): delay until a frame reaches the robot (>= 0)
        phase_s: 0.0              #   optional (0): first capture time, in [0, 1 / rate_hz)
        intrinsics: {f: 3.0, kappa1: 0.005, cx: 162.3, cy: 118.7, sx: 1.0,   # optional; Tsai's model
                     ncx: 320, nfx: 320, dx: 0.01, dy: 0.01, width: 320, height: 240}  # (mm, 1/mm², px)
    people:                       # optional: walkers, each along its own route
      - route: [[0.8, 5.4], [16.3, 5.4]]  # waypoints [x, y] in free space, legs clear of walls;
        speed: 0.8                #   m/s (>= 0)                     one waypoint = standing still
        radius: 0.2               #   optional (0.22): body radius, as the laser and the robot meet it
        height: 1.75              #   optional (1.75): body height, as the cameras see it
        mode: pingpong            #   optional (pingpong): pingpong (there and back) | loop
        start_offset: 3.0         #   optional (0): metres along the walking cycle where it starts
        pause_s: 2.0              #   optional (0): seconds standing at each waypoint
        colour: [60, 40, 170]     #   optional: BGR shirt (default: the simulator's palette)
    occluders:                    # optional: people standing still to block a camera's view
      - id: person_in_cam1        #   (the paper's experiment 4.3)
        camera: cam1              #   the camera whose visible floor it must stand in
        position: [9.3, 6.6]
        radius: 0.22              #   optional (0.22)
        height: 1.75              #   optional (1.75)
        colour: [30, 30, 200]     #   optional (BGR red)

Loading validates everything once and refuses what it does not understand: unknown keys,
malformed numbers, a place or waypoint in a wall, an unknown place in a path, a camera that sees
no free floor, an occluder outside its camera's view — each an error naming the file and field.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray

from filters.camera_model import TsaiCamera, TsaiIntrinsics
from filters.maps import MapFileError, OccupancyGrid, load_map
from filters.navigation.planner import grid_dijkstra
from filters.visibility import line_of_sight, visible_floor_mask
from filters.yaml_file import read_yaml

from .appearance import DEFAULT_ROBOT
from .camera import CameraSpec
from .people import MODES as PERSON_MODES
from .people import PersonSpec

ROBOT_RADIUS = 0.25
#: Automatic scenarios: a place where a camera must see the robot lies at least this far (m)
#: inside the camera's view *of the robot's marker* (see :func:`marker_view_core`).
VIEW_MARGIN = 0.5
#: Automatic scenarios: B→C, from camera 1's view to camera 2's, is one straight drive this long (m).
PATH_LEG_RANGE = (1.5, 10.0)
# Angles are stored rounded to this many decimals of a degree, so that a scenario written and
# read back is equal to itself bit for bit (radians → degrees → radians is not exact otherwise).
_DEG_DECIMALS = 6


class ScenarioError(ValueError):
    """A scenario file is missing or malformed; the message names the file and the field."""


# ---------------------------------------------------------------------- data
@dataclass(frozen=True)
class Occluder:
    """A person standing still inside ``camera``'s view (the paper's experiment 4.3)."""

    id: str
    camera: str
    position: tuple[float, float]
    radius: float = 0.22
    height: float = 1.75
    colour: tuple[int, int, int] = (30, 30, 200)

    def as_person(self) -> PersonSpec:
        """The same person as a walker who never moves (a one-point route), for the simulator."""
        return PersonSpec(route=(self.position,), speed=0.0, radius=self.radius, height=self.height, colour=self.colour)


PathEntry = str | tuple[float, float]


@dataclass(frozen=True)
class Scenario:
    """A map and what stands in it. ``places`` are (x, y, theta) with theta in radians."""

    map_path: Path
    grid: OccupancyGrid = field(compare=False, repr=False)
    places: dict[str, tuple[float, float, float]]
    paths: dict[str, tuple[PathEntry, ...]] = field(default_factory=dict)
    cameras: tuple[CameraSpec, ...] = ()
    people: tuple[PersonSpec, ...] = ()
    occluders: tuple[Occluder, ...] = ()
    name: str = ""
    description: str = ""

    def camera_mount(self, camera_id: str) -> CameraSpec:
        for mount in self.cameras:
            if mount.id == camera_id:
                return mount
        raise KeyError(f"scenario {self.name!r} has no camera {camera_id!r}; it has {[c.id for c in self.cameras]}")

    def camera(self, camera_id: str) -> TsaiCamera:
        """The true camera ``camera_id`` (the simulator's; the robot must calibrate its own)."""
        return self.camera_mount(camera_id).camera()

    @cached_property
    def visible_masks(self) -> dict[str, NDArray[np.bool_]]:
        """Each camera's true visible floor (read-only masks), computed once."""
        masks = {}
        for mount in self.cameras:
            mask = visible_floor_mask(mount.camera(), self.grid)
            mask.flags.writeable = False
            masks[mount.id] = mask
        return masks

    def path_points(self, path_name: str) -> NDArray[np.float64]:
        """(N, 2) waypoints of a named path, places resolved to their (x, y)."""
        if path_name not in self.paths:
            raise KeyError(f"scenario {self.name!r} has no path {path_name!r}; it has {sorted(self.paths)}")
        points = [self.places[e][:2] if isinstance(e, str) else e for e in self.paths[path_name]]
        return np.asarray(points, dtype=np.float64)


# ---------------------------------------------------------------------- validation helpers
class _Reader:
    """Strict accessors over the parsed YAML; every error names the file and the field."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.path}: field '{where}' {message}")

    def mapping(self, value: Any, where: str, required: Sequence[str], optional: Sequence[str] = ()) -> dict:
        if not isinstance(value, Mapping):
            raise self.fail(where, f"must be a mapping, got {value!r}")
        allowed = (*required, *optional)
        unknown = [k for k in value if k not in allowed]
        if unknown:
            raise self.fail(
                f"{where}.{unknown[0]}" if where else str(unknown[0]),
                f"is not a known key (known: {', '.join(allowed)})",
            )
        missing = [k for k in required if k not in value]
        if missing:
            raise self.fail(f"{where}.{missing[0]}" if where else missing[0], "is missing")
        return dict(value)

    def number(self, value: Any, where: str, minimum: float | None = None, strict: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(where, f"must be a finite number, got {value!r}")
        if minimum is not None and (value <= minimum if strict else value < minimum):
            raise self.fail(where, f"must be {'>' if strict else '>='} {minimum}, got {value!r}")
        return float(value)

    def point(self, value: Any, where: str, dim: int) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != dim:
            raise self.fail(where, f"must be a list of {dim} numbers, got {value!r}")
        return tuple(self.number(v, f"{where}[{i}]") for i, v in enumerate(value))

    def text(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value:
            raise self.fail(where, f"must be a non-empty string, got {value!r}")
        return value

    def colour(self, value: Any, where: str) -> tuple[int, int, int]:
        if (
            not isinstance(value, (list, tuple))
            or len(value) != 3
            or not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 for v in value)
        ):
            raise self.fail(where, f"must be [b, g, r] integers in 0..255, got {value!r}")
        return (int(value[0]), int(value[1]), int(value[2]))

    def named(self, value: Any, where: str) -> dict:
        """A mapping whose keys are names chosen by the author (places, paths)."""
        if not isinstance(value, Mapping):
            raise self.fail(where, f"must be a mapping of names, got {value!r}")
        for key in value:
            if not isinstance(key, str):
                raise self.fail(f"{where}.{key}", "must be named by a string")
        return dict(value)

    def sequence(self, value: Any, where: str) -> list:
        if not isinstance(value, (list, tuple)):
            raise self.fail(where, f"must be a list, got {value!r}")
        return list(value)

    def free_point(self, grid: OccupancyGrid, xy: Sequence[float], where: str, what: str) -> None:
        if bool(grid.is_blocked(np.asarray(xy[:2]))):
            raise self.fail(where, f"puts {what} at ({xy[0]}, {xy[1]}), which is in a wall or outside free space")


_INTRINSIC_KEYS = ("f", "kappa1", "cx", "cy", "sx", "ncx", "nfx", "dx", "dy", "width", "height")
_CAMERA_KEYS = ("id", "position", "yaw_deg", "pitch_deg")
_CAMERA_OPTIONAL = ("roll_deg", "rate_hz", "latency_s", "phase_s", "intrinsics")
_PERSON_KEYS = ("route", "speed")
_PERSON_OPTIONAL = ("radius", "height", "mode", "start_offset", "pause_s", "colour")
_OCCLUDER_KEYS = ("id", "camera", "position")
_OCCLUDER_OPTIONAL = ("radius", "height", "colour")


def _radians(degrees: float) -> float:
    return math.radians(round(degrees, _DEG_DECIMALS))


def _degrees(radians: float) -> float:
    return round(math.degrees(radians), _DEG_DECIMALS)


def _parse_intrinsics(reader: _Reader, value: Any, where: str) -> TsaiIntrinsics:
    raw = reader.mapping(value, where, required=("f", "kappa1", "cx", "cy"), optional=_INTRINSIC_KEYS[4:])
    values: dict[str, Any] = {}
    for key, item in raw.items():
        if key in ("width", "height"):
            if isinstance(item, bool) or not isinstance(item, int) or item <= 0:
                raise reader.fail(f"{where}.{key}", f"must be a positive integer, got {item!r}")
            values[key] = item
        else:
            values[key] = reader.number(item, f"{where}.{key}")
    try:
        return TsaiIntrinsics(**values)
    except ValueError as exc:
        raise reader.fail(where, f"is invalid: {exc}") from exc


def _parse_camera(reader: _Reader, value: Any, where: str, grid: OccupancyGrid) -> CameraSpec:
    raw = reader.mapping(value, where, _CAMERA_KEYS, _CAMERA_OPTIONAL)
    position = reader.point(raw["position"], f"{where}.position", 3)
    if position[2] <= 0:
        raise reader.fail(f"{where}.position", f"must have a positive height z, got {position[2]}")
    if not bool(grid.in_bounds(grid.world_to_cell(np.asarray(position[:2])))):
        raise reader.fail(f"{where}.position", f"({position[0]}, {position[1]}) is outside the map")
    intrinsics = (
        _parse_intrinsics(reader, raw["intrinsics"], f"{where}.intrinsics")
        if "intrinsics" in raw
        else default_intrinsics()
    )
    camera_id = reader.text(raw["id"], f"{where}.id")
    try:
        mount = CameraSpec(
            id=camera_id,
            position=(position[0], position[1], position[2]),
            yaw=_radians(reader.number(raw["yaw_deg"], f"{where}.yaw_deg")),
            pitch=_radians(reader.number(raw["pitch_deg"], f"{where}.pitch_deg")),
            roll=_radians(reader.number(raw.get("roll_deg", 0.0), f"{where}.roll_deg")),
            intrinsics=intrinsics,
            rate_hz=reader.number(raw.get("rate_hz", 10.0), f"{where}.rate_hz", minimum=0.0, strict=True),
            latency_s=reader.number(raw.get("latency_s", 0.1), f"{where}.latency_s", minimum=0.0),
            phase_s=reader.number(raw.get("phase_s", 0.0), f"{where}.phase_s", minimum=0.0),
        )
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise reader.fail(where, f"is invalid: {exc}") from exc
    if not np.any(visible_floor_mask(mount.camera(), grid)):
        raise reader.fail(where, f"describes camera {mount.id!r}, which sees no free floor")
    return mount


def _parse_person(reader: _Reader, value: Any, where: str, grid: OccupancyGrid) -> PersonSpec:
    raw = reader.mapping(value, where, _PERSON_KEYS, _PERSON_OPTIONAL)
    waypoints = reader.sequence(raw["route"], f"{where}.route")
    if not waypoints:
        raise reader.fail(f"{where}.route", "needs at least one waypoint")
    route = []
    for i, item in enumerate(waypoints):
        xy = reader.point(item, f"{where}.route[{i}]", 2)
        reader.free_point(grid, xy, f"{where}.route[{i}]", "a waypoint")
        route.append((xy[0], xy[1]))
    mode = raw.get("mode", "pingpong")
    if mode not in PERSON_MODES:
        raise reader.fail(f"{where}.mode", f"must be one of {', '.join(PERSON_MODES)}, got {mode!r}")
    legs = list(range(len(route) - 1)) + ([len(route) - 1] if mode == "loop" and len(route) > 2 else [])
    for i in legs:
        j = (i + 1) % len(route)
        if not line_of_sight(grid, route[i], [route[j]])[0]:
            raise reader.fail(f"{where}.route", f"leg {i}→{j} from {route[i]} to {route[j]} crosses a wall")
    colour = reader.colour(raw["colour"], f"{where}.colour") if raw.get("colour") is not None else None
    try:
        return PersonSpec(
            route=tuple(route),
            speed=reader.number(raw["speed"], f"{where}.speed", minimum=0.0),
            radius=reader.number(raw.get("radius", 0.22), f"{where}.radius", minimum=0.0, strict=True),
            height=reader.number(raw.get("height", 1.75), f"{where}.height", minimum=0.0, strict=True),
            mode=mode,
            start_offset=reader.number(raw.get("start_offset", 0.0), f"{where}.start_offset", minimum=0.0),
            pause_s=reader.number(raw.get("pause_s", 0.0), f"{where}.pause_s", minimum=0.0),
            colour=colour,
        )
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise reader.fail(where, f"is invalid: {exc}") from exc


def _parse_occluder(
    reader: _Reader, value: Any, where: str, grid: OccupancyGrid, cameras: Sequence[CameraSpec]
) -> Occluder:
    raw = reader.mapping(value, where, _OCCLUDER_KEYS, _OCCLUDER_OPTIONAL)
    xy = reader.point(raw["position"], f"{where}.position", 2)
    reader.free_point(grid, xy, f"{where}.position", "the occluder")
    camera_id = reader.text(raw["camera"], f"{where}.camera")
    mounts = {m.id: m for m in cameras}
    if camera_id not in mounts:
        known = ", ".join(mounts) or "none"
        raise reader.fail(f"{where}.camera", f"names unknown camera {camera_id!r} (known: {known})")
    mask = visible_floor_mask(mounts[camera_id].camera(), grid)
    row, col = grid.world_to_cell(np.asarray(xy))
    if not mask[row, col]:
        raise reader.fail(f"{where}.position", f"({xy[0]}, {xy[1]}) is not in camera {camera_id!r}'s visible floor")
    occluder = Occluder(
        id=reader.text(raw["id"], f"{where}.id"),
        camera=camera_id,
        position=(xy[0], xy[1]),
        radius=reader.number(raw.get("radius", 0.22), f"{where}.radius", minimum=0.0, strict=True),
        height=reader.number(raw.get("height", 1.75), f"{where}.height", minimum=0.0, strict=True),
        colour=reader.colour(raw.get("colour", [30, 30, 200]), f"{where}.colour"),
    )
    try:
        occluder.as_person()  # the simulator's own checks (e.g. no shirt the marker detector would take)
    except ValueError as exc:
        raise reader.fail(where, f"is invalid: {exc}") from exc
    return occluder


# ---------------------------------------------------------------------- reading and writing
def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML (and the map it names)."""
    scenario_path = Path(path)
    reader = _Reader(scenario_path)
    raw = reader.mapping(
        read_yaml(scenario_path, ScenarioError, "scenario file"),
        "",
        required=("map", "places"),
        optional=("name", "description", "paths", "cameras", "people", "occluders"),
    )
    map_name = reader.text(raw["map"], "map")
    map_path = Path(map_name) if Path(map_name).is_absolute() else scenario_path.parent / map_name
    try:
        grid = load_map(map_path)
    except MapFileError as exc:
        raise ScenarioError(f"{scenario_path}: field 'map' names a map that cannot be read: {exc}") from exc

    places = _parse_places(reader, raw["places"], grid)
    paths = _parse_paths(reader, raw.get("paths") or {}, places, grid)
    cameras = tuple(
        _parse_camera(reader, item, f"cameras[{i}]", grid)
        for i, item in enumerate(reader.sequence(raw.get("cameras") or [], "cameras"))
    )
    ids = [c.id for c in cameras]
    for i, camera_id in enumerate(ids):
        if camera_id in ids[:i]:
            raise reader.fail(f"cameras[{i}].id", f"repeats camera id {camera_id!r}")
    people = tuple(
        _parse_person(reader, item, f"people[{i}]", grid)
        for i, item in enumerate(reader.sequence(raw.get("people") or [], "people"))
    )
    occluders = tuple(
        _parse_occluder(reader, item, f"occluders[{i}]", grid, cameras)
        for i, item in enumerate(reader.sequence(raw.get("occluders") or [], "occluders"))
    )
    return Scenario(
        map_path=map_path.resolve(),
        grid=grid,
        places=places,
        paths=paths,
        cameras=cameras,
        people=people,
        occluders=occluders,
        name=str(raw.get("name", "") or ""),
        description=str(raw.get("description", "") or ""),
    )


def _parse_places(reader: _Reader, value: Any, grid: OccupancyGrid) -> dict[str, tuple[float, float, float]]:
    """The scenario's named places, each a free pose (x, y, θ)."""
    places: dict[str, tuple[float, float, float]] = {}
    raw_places = reader.named(value, "places")
    if not raw_places:
        raise reader.fail("places", "must name at least one place")
    for name, value in raw_places.items():
        where = f"places.{name}"
        pose = reader.mapping(value, where, required=("x", "y"), optional=("theta_deg",))
        x = reader.number(pose["x"], f"{where}.x")
        y = reader.number(pose["y"], f"{where}.y")
        theta = _radians(reader.number(pose.get("theta_deg", 0.0), f"{where}.theta_deg"))
        reader.free_point(grid, (x, y), where, f"place {name!r}")
        places[name] = (x, y, theta)
    return places


def _parse_paths(
    reader: _Reader, value: Any, places: Mapping[str, Any], grid: OccupancyGrid
) -> dict[str, tuple[PathEntry, ...]]:
    """The scenario's named paths: place names or free waypoints, at least two each."""
    paths: dict[str, tuple[PathEntry, ...]] = {}
    raw_paths = reader.named(value, "paths")
    for name, entries in raw_paths.items():
        where = f"paths.{name}"
        items = reader.sequence(entries, where)
        if len(items) < 2:
            raise reader.fail(where, f"needs at least 2 entries, got {len(items)}")
        resolved: list[PathEntry] = []
        for i, entry in enumerate(items):
            if isinstance(entry, str):
                if entry not in places:
                    raise reader.fail(f"{where}[{i}]", f"names unknown place {entry!r} (known: {', '.join(places)})")
                resolved.append(entry)
            else:
                xy = reader.point(entry, f"{where}[{i}]", 2)
                reader.free_point(grid, xy, f"{where}[{i}]", "a waypoint")
                resolved.append((xy[0], xy[1]))
        paths[str(name)] = tuple(resolved)
    return paths


def scenario_to_dict(scenario: Scenario, relative_to: Path) -> dict[str, Any]:
    """The YAML document of ``scenario``, its map path relative to folder ``relative_to``."""
    map_ref = os.path.relpath(scenario.map_path, relative_to.resolve())
    document: dict[str, Any] = {"map": map_ref}
    if scenario.name:
        document["name"] = scenario.name
    if scenario.description:
        document["description"] = scenario.description
    document["places"] = {
        name: {"x": float(x), "y": float(y), "theta_deg": _degrees(theta)}
        for name, (x, y, theta) in scenario.places.items()
    }
    if scenario.paths:
        document["paths"] = {
            name: [e if isinstance(e, str) else [float(e[0]), float(e[1])] for e in entries]
            for name, entries in scenario.paths.items()
        }
    if scenario.cameras:
        document["cameras"] = [
            {
                "id": m.id,
                "position": [float(v) for v in m.position],
                "yaw_deg": _degrees(m.yaw),
                "pitch_deg": _degrees(m.pitch),
                "roll_deg": _degrees(m.roll),
                "rate_hz": float(m.rate_hz),
                "latency_s": float(m.latency_s),
                **({"phase_s": float(m.phase_s)} if m.phase_s else {}),
                "intrinsics": {
                    k: (int(getattr(m.intrinsics, k)) if k in ("width", "height") else float(getattr(m.intrinsics, k)))
                    for k in _INTRINSIC_KEYS
                },
            }
            for m in scenario.cameras
        ]
    if scenario.people:
        document["people"] = [
            {
                "route": [[float(x), float(y)] for x, y in p.route],
                "speed": float(p.speed),
                "radius": float(p.radius),
                "height": float(p.height),
                "mode": p.mode,
                "start_offset": float(p.start_offset),
                "pause_s": float(p.pause_s),
                **({"colour": list(p.colour)} if p.colour is not None else {}),
            }
            for p in scenario.people
        ]
    if scenario.occluders:
        document["occluders"] = [
            {
                "id": o.id,
                "camera": o.camera,
                "position": [float(o.position[0]), float(o.position[1])],
                "radius": float(o.radius),
                "height": float(o.height),
                "colour": list(o.colour),
            }
            for o in scenario.occluders
        ]
    return document


def save_scenario(scenario: Scenario, path: str | Path, header: str | None = None) -> Path:
    """Write ``scenario`` as YAML at ``path`` (map referenced relative to it); returns the path.

    Leaf lists and mappings are written inline so the file stays small and readable.
    """
    scenario_path = Path(path)
    scenario_path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(
        scenario_to_dict(scenario, scenario_path.parent), sort_keys=False, default_flow_style=None, width=130
    )
    scenario_path.write_text((header or "") + text)
    return scenario_path


# ---------------------------------------------------------------------- automatic scenarios
def default_intrinsics(cx: float = 160.0, cy: float = 120.0) -> TsaiIntrinsics:
    """The 320×240 camera the project simulates by default (f = 3 mm, κ1 = 5e-3 /mm²)."""
    return TsaiIntrinsics(f=3.0, kappa1=5.0e-3, cx=cx, cy=cy)


def is_drivable(grid: OccupancyGrid, waypoints: NDArray[np.float64], radius: float = ROBOT_RADIUS) -> bool:
    """Whether a disc of ``radius`` driven along straight segments between ``waypoints`` (N, 2)
    stays clear of every blocked cell, judged conservatively from the distance field."""
    points = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    if points.shape[0] == 1:
        samples = points
    else:
        pieces = []
        for p, q in itertools.pairwise(points):
            n = max(2, math.ceil(np.hypot(*(q - p)) / (0.5 * grid.resolution)) + 1)
            pieces.append(p + np.linspace(0.0, 1.0, n)[:, None] * (q - p))
        samples = np.concatenate(pieces)
    # the distance field is centre-to-centre; a point and a blocked cell's edge are each within
    # half a diagonal of their centres
    margin = math.sqrt(2.0) * grid.resolution
    return bool(np.all(grid.clearance(samples) - margin >= radius))


def _wall_candidates(grid: OccupancyGrid) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Free cells touching a blocked cell, with the unit normal pointing into free space."""
    free = grid.free
    padded = np.pad(~free, 1, constant_values=True)
    touching = (padded[:-2, 1:-1] | padded[2:, 1:-1] | padded[1:-1, :-2] | padded[1:-1, 2:]) & free
    rows, cols = np.nonzero(touching)
    grad_row, grad_col = np.gradient(grid.distance.astype(np.float64))
    normal = np.stack([grad_col[rows, cols], grad_row[rows, cols]], axis=1)
    length = np.linalg.norm(normal, axis=1)
    keep = length > 1e-9
    return np.stack([rows, cols], axis=1)[keep], normal[keep] / length[keep, None]


def _aim_camera(
    grid: OccupancyGrid,
    rng: np.random.Generator,
    cell: NDArray[np.int64],
    normal: NDArray[np.float64],
    intrinsics: TsaiIntrinsics,
    camera_id: str,
    reach_m: float = 5.0,
) -> CameraSpec | None:
    """A mount on the wall at ``cell``, 2.5–3 m up, aimed at the centroid of the free floor it
    overlooks (free cells within ``reach_m`` in front of the wall and in line of sight)."""
    centre = grid.cell_to_world(cell)
    position_xy = centre - normal * 0.4 * grid.resolution  # against the wall, inside the free cell
    radius_cells = math.ceil(reach_m / grid.resolution)
    r0, c0 = np.maximum(cell - radius_cells, 0)
    r1, c1 = np.minimum(cell + radius_cells + 1, grid.shape)
    rows, cols = np.nonzero(grid.free[r0:r1, c0:c1])
    if rows.size == 0:
        return None
    stride = max(1, rows.size // 4000)
    xy = grid.cell_to_world(np.stack([rows[::stride] + r0, cols[::stride] + c0], axis=1))
    offset = xy - position_xy
    near = (np.hypot(offset[:, 0], offset[:, 1]) <= reach_m) & (offset @ normal > 0.3)
    if not np.any(near):
        return None
    xy = xy[near]
    seen = line_of_sight(grid, position_xy, xy)
    if np.count_nonzero(seen) < 10:
        return None
    target = xy[seen].mean(axis=0)
    distance = float(np.hypot(*(target - position_xy)))
    height = round(float(rng.uniform(2.5, 3.0)), 3)
    yaw = math.atan2(target[1] - position_xy[1], target[0] - position_xy[0])
    pitch = float(np.clip(math.atan2(height, max(distance, 1e-6)), math.radians(30.0), math.radians(75.0)))
    return CameraSpec(
        id=camera_id,
        position=(round(float(position_xy[0]), 4), round(float(position_xy[1]), 4), height),
        yaw=_radians(math.degrees(yaw)),
        pitch=_radians(math.degrees(pitch)),
        roll=0.0,
        intrinsics=intrinsics,
        rate_hz=10.0,
        latency_s=0.1,
    )


def marker_view_core(camera: TsaiCamera, grid: OccupancyGrid, margin: float = VIEW_MARGIN) -> NDArray[np.bool_]:
    """Free cells where ``camera`` sees the robot's marker with at least ``margin`` metres of its
    view on every side (where the view is narrower, its deepest cells).

    Why the marker and not the floor: the robot is detected where its marker — at
    ``DEFAULT_ROBOT.marker_height`` — is imaged, and that view ends short of the floor view at
    its far side (by 0.5–0.7 m for a camera 2.5–3 m up). Why the margin: a path's corner is cut
    (pure pursuit) and the first detection needs a few frames in a row, so a place on the view's
    edge can be passed unseen."""
    return _view_core(visible_floor_mask(camera, grid, float(DEFAULT_ROBOT.marker_height)), grid.resolution, margin)


def _view_core(view: NDArray[np.bool_], resolution: float, margin: float = VIEW_MARGIN) -> NDArray[np.bool_]:
    """The cells of ``view`` at least ``margin`` metres from its edge (else its deepest ones)."""
    if not view.any():
        return view
    padded = np.pad(view, 1).astype(np.uint8)  # outside the map is outside the view
    depth = cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1] * resolution
    return view & (depth >= min(float(margin), float(depth.max())))


def _metres_in(grid: OccupancyGrid, mask: NDArray[np.bool_], p: NDArray[np.float64], q: NDArray[np.float64]) -> float:
    """Length (m) of the straight leg p→q that lies in ``mask``, sampled every 5 cm."""
    length = float(np.hypot(*(q - p)))
    n = max(2, math.ceil(length / 0.05) + 1)
    rc = grid.world_to_cell(p + np.linspace(0.0, 1.0, n)[:, None] * (q - p))
    return float(np.count_nonzero(mask[rc[:, 0], rc[:, 1]])) * length / n


def _place_cells(grid: OccupancyGrid, allowed: NDArray[np.bool_], clearance: float = 0.6) -> NDArray[np.float64]:
    """The cells :func:`_pick_cell` draws places from (the best clearance available up to
    ``clearance``), thinned to a 0.5 m lattice, as (K, 2) world points."""
    distance = np.where(allowed, grid.distance, 0.0)
    best = float(distance.max())
    if best <= 0.0:
        return np.zeros((0, 2))
    stride = max(1, round(0.5 / grid.resolution))
    rows, cols = np.nonzero(distance >= min(clearance, best))
    keep = (rows % stride == 0) & (cols % stride == 0)
    if not keep.any():
        keep[:] = True
    return grid.cell_to_world(np.stack([rows[keep], cols[keep]], axis=1))


def _straight_reach(
    grid: OccupancyGrid, sources: NDArray[np.float64], targets: NDArray[np.float64], max_checks: int = 300
) -> bool:
    """Whether some source and target point are one straight, drivable leg of
    ``PATH_LEG_RANGE`` metres apart (the shortest such legs are checked first, at most
    ``max_checks``)."""
    if sources.shape[0] == 0 or targets.shape[0] == 0:
        return False
    gap = np.hypot(*(sources[:, None, :] - targets[None, :, :]).transpose(2, 0, 1))
    lo, hi = PATH_LEG_RANGE
    i, j = np.nonzero((gap >= lo) & (gap <= hi))
    order = np.argsort(gap[i, j], kind="stable")[:max_checks]
    return any(is_drivable(grid, np.stack([sources[i[k]], targets[j[k]]])) for k in order)


def place_cameras(
    grid: OccupancyGrid,
    rng: np.random.Generator,
    n_cameras: int = 2,
    n_candidates: int = 48,
    watched: NDArray[np.bool_] | None = None,
) -> tuple[CameraSpec, ...]:
    """Cameras on walls overlooking free floor, with pairwise disjoint views.

    Candidates are wall cells drawn from ``rng``; among those that see the most floor one is
    chosen at random (so seeds differ), then, each in turn, the largest whose view shares no
    cell with the chosen ones — preferring views the robot can reach from camera 1's in one
    straight drive of ``PATH_LEG_RANGE`` metres between the cores of the two views of its
    marker (:func:`marker_view_core`). Why: the robot learns where a camera looks only by
    driving the scenario's path (A → B in camera 1's view → C in camera 2's) until the camera
    reports it, and that path is straight legs of at most 10 m; a camera at the far end of a
    big map (the nav2 depot's, the warehouse's) is never met and cannot be self-calibrated.
    Only when no disjoint view is within reach is the largest taken anyway. Fewer than
    ``n_cameras`` are returned when the map has no room for disjoint views. ``watched``: floor
    cells that cameras already in place see; a candidate whose view shares one is left out.
    Deterministic from ``rng`` (the reach test draws nothing).
    """
    if n_cameras < 1:
        raise ValueError(f"n_cameras must be >= 1, got {n_cameras}")
    cells, normals = _wall_candidates(grid)
    if cells.shape[0] == 0:
        raise ValueError(f"map {grid.name!r}: no wall borders free floor, so no camera can be placed")
    # prefer walls in front of open floor: the cell 1 m inward must be free with some clearance
    probe = grid.cell_to_world(cells) + normals * min(1.0, 0.5 * float(grid.distance.max()) + 0.1)
    open_floor = grid.clearance(probe) >= min(0.5, 0.6 * float(grid.distance.max()))
    pool = np.nonzero(open_floor)[0] if np.count_nonzero(open_floor) >= n_cameras else np.arange(cells.shape[0])
    picks = rng.choice(pool, size=min(n_candidates, pool.size), replace=False)
    mounts, views = _candidate_mounts(grid, rng, cells[picks], normals[picks], watched)
    if not mounts:
        raise ValueError(f"map {grid.name!r}: no wall position overlooks enough free floor for a camera")
    areas = np.array([v.size for v in views], dtype=np.float64)
    k = len(mounts)
    overlap = np.eye(k, dtype=bool)
    for i in range(k):
        for j in range(i + 1, k):
            overlap[i, j] = overlap[j, i] = np.intersect1d(views[i], views[j], assume_unique=True).size > 0
    place_cells: dict[int, NDArray[np.float64]] = {}  # computed when first asked: a view costs a ray cast

    def cells_of(i: int) -> NDArray[np.float64]:
        if i not in place_cells:
            place_cells[i] = _place_cells(grid, marker_view_core(mounts[i].camera(), grid) & grid.free)
        return place_cells[i]

    def greedy(first: int) -> list[int]:
        chosen = [first]
        while len(chosen) < n_cameras:
            fits = np.nonzero(~overlap[chosen].any(axis=0))[0]
            if fits.size == 0:
                break
            by_area = fits[np.argsort(-areas[fits], kind="stable")]
            near = (int(j) for j in by_area if _straight_reach(grid, cells_of(first), cells_of(int(j))))
            chosen.append(next(near, int(by_area[0])))
        return chosen

    # the first camera: one of the candidates seeing the most floor, chosen at random
    good = np.nonzero(areas >= 0.5 * areas.max())[0]
    chosen = greedy(int(good[rng.integers(good.size)]))
    if len(chosen) < n_cameras:
        # small maps: try every first pick, largest views first, for one that fits them all
        for first in np.argsort(-areas, kind="stable"):
            attempt = greedy(int(first))
            if len(attempt) > len(chosen):
                chosen = attempt
            if len(chosen) == n_cameras:
                break
    return tuple(replace(mounts[i], id=f"cam{k + 1}") for k, i in enumerate(chosen))


def _candidate_mounts(
    grid: OccupancyGrid,
    rng: np.random.Generator,
    cells: NDArray[np.int64],
    normals: NDArray[np.float64],
    watched: NDArray[np.bool_] | None,
) -> tuple[list[CameraSpec], list[NDArray[np.int64]]]:
    """A mount aimed from each wall cell (:func:`_aim_camera`, its principal point and reach drawn
    from ``rng``) and the flat indices of the floor cells it sees; a mount that sees fewer than 10
    cells, or any ``watched`` one, is left out."""
    mounts: list[CameraSpec] = []
    views: list[NDArray[np.int64]] = []
    for cell, normal in zip(cells, normals, strict=True):
        cx, cy = 160.0 + rng.uniform(-3.0, 3.0), 120.0 + rng.uniform(-3.0, 3.0)
        intrinsics = default_intrinsics(round(float(cx), 2), round(float(cy), 2))
        reach = float(rng.uniform(2.0, 5.0))
        mount = _aim_camera(grid, rng, cell, normal, intrinsics, "cam", reach_m=reach)
        if mount is None:
            continue
        view = np.flatnonzero(visible_floor_mask(mount.camera(), grid))
        if watched is not None and watched.flat[view].any():
            continue
        if view.size >= 10:
            mounts.append(mount)
            views.append(view)
    return mounts, views


def _pick_cell(
    grid: OccupancyGrid, rng: np.random.Generator, allowed: NDArray[np.bool_], clearance: float, count: int = 1
) -> NDArray[np.float64]:
    """Up to ``count`` random cell centres (as (x, y)) of ``allowed`` with the best clearance
    available up to ``clearance``, in random order."""
    distance = np.where(allowed, grid.distance, 0.0)
    best = float(distance.max())
    if best <= 0.0:
        return np.zeros((0, 2))
    rows, cols = np.nonzero(distance >= min(clearance, best))
    order = rng.permutation(rows.size)[:count]
    return grid.cell_to_world(np.stack([rows[order], cols[order]], axis=1))


#: Automatic scenarios: a path that runs this far (m) through camera 2's view of the marker
#: meets it (the zig-zag starts after three detections in ten frames: 0.3 m at 0.3 m/s).
_MEETS_VIEW_M = 0.5

_NEIGHBOURS = tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc)


def route_into(
    grid: OccupancyGrid, start: NDArray[np.float64], target: NDArray[np.bool_], radius: float = ROBOT_RADIUS
) -> NDArray[np.float64] | None:
    """The shortest way (fewest 8-connected cell steps) for a disc of ``radius`` from ``start``
    (x, y) into ``target`` (a cell mask), pulled taut into straight legs that :func:`is_drivable`
    accepts: (K, 2) world points from ``start`` to a cell of ``target``, or None when no cell of
    ``target`` is reachable. Why: on a floor of rooms and doors no straight
    leg may join two cameras' views, and the robot meets a camera only on the scenario's path."""
    margin = math.sqrt(2.0) * grid.resolution  # as is_drivable: centre-to-centre distances
    passable = grid.distance - margin >= radius
    rows, cols = grid.shape
    r0, c0 = (int(v) for v in grid.world_to_cell(np.asarray(start, dtype=np.float64)))
    if not (0 <= r0 < rows and 0 <= c0 < cols) or not passable[r0, c0]:
        return None
    # Every step (diagonal too) costs one: the cost-to-come is a count of steps, final for every
    # cell up to the nearest target cell's count once that cell is settled.
    steps = grid_dijkstra(np.where(passable, 1.0, np.inf), r0 * cols + c0, diagonal_step=1.0, stop_at=target)[0]
    steps = steps.reshape(grid.shape)
    k = float(np.min(steps[target], initial=np.inf))
    if not math.isfinite(k):
        return None
    # walk back down the steps from the reached target cell with the most clearance
    ends = np.argwhere((steps == k) & target)
    r, c = ends[int(np.argmax(grid.distance[ends[:, 0], ends[:, 1]]))]
    cells = [(int(r), int(c))]
    while k > 0:
        k -= 1
        back = [
            (r + dr, c + dc)
            for dr, dc in _NEIGHBOURS
            if 0 <= r + dr < rows and 0 <= c + dc < cols and steps[r + dr, c + dc] == k
        ]
        r, c = max(back, key=lambda rc: float(grid.distance[rc]))
        cells.append((int(r), int(c)))
    points = grid.cell_to_world(np.array(cells[::-1]))
    points[0] = np.asarray(start, dtype=np.float64)[:2]
    return _pull_taut(grid, points, radius)


def _pull_taut(grid: OccupancyGrid, points: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """The fewest corners of a drivable polyline: from each corner, the farthest point along it
    that one straight drivable leg reaches (a neighbouring cell always is)."""
    corners, i, last = [0], 0, len(points) - 1
    while i < last:
        j = i + 1
        while j < last and is_drivable(grid, points[[i, j + 1]], radius):
            j += 1
        corners.append(j)
        i = j
    return points[corners]


def _auto_places(
    grid: OccupancyGrid,
    rng: np.random.Generator,
    masks: Sequence[NDArray[np.bool_]],
    marker_views: Sequence[NDArray[np.bool_]],
    clearance: float = 0.6,
) -> tuple[dict[str, tuple[float, float, float]], list[tuple[float, float]]]:
    """A, B, C with B in camera 1's view, C preferably in camera 2's, A outside camera 1's view,
    and A→B→C drivable in straight segments wherever the map allows it; and the waypoints
    between B and C (none unless B → C must turn corners).

    ``masks`` are the cameras' floor views, ``marker_views`` where they see the robot's marker.
    B and C are drawn from the cores of the views of the marker (:func:`marker_view_core`),
    where the robot driving the path is surely seen — a place on the floor view's far edge is
    not: the nav2 warehouse's B was 0.3 m outside the view of the marker, and its camera never
    saw the robot. Without a C in camera 2's core, the A and C whose legs run longest through
    camera 2's view of the marker (the robot must meet camera 2 on the path to calibrate it);
    when no path from a B in camera 1's core meets camera 2 at all (the turtlebot3 world's
    pillars), B may lie anywhere in camera 1's view of the marker, then of the floor."""
    free = grid.free
    cores = [_view_core(view, grid.resolution) for view in marker_views]
    best: tuple[float, tuple[NDArray[np.float64], ...] | None] = (-math.inf, None)
    for b_allowed in (cores[0], marker_views[0], masks[0]):
        score, places = _search_places(grid, rng, masks, marker_views, cores, b_allowed & free, clearance)
        if places is not None and score > best[0]:
            best = (score, places)
        if best[0] >= _MEETS_VIEW_M:
            break
    if best[1] is None:
        raise ValueError(f"map {grid.name!r}: not enough free space for places A, B, C")
    a, b, c = best[1]
    via = np.zeros((0, 2))
    if best[0] < _MEETS_VIEW_M and len(cores) > 1:
        # No straight B → C meets camera 2 (rooms and doors: the intel lab, generated offices):
        # C is then the end of the shortest way from B to well inside camera 2's view of the marker.
        route = route_into(grid, b, _inner(cores[1] & free, grid, _MEETS_VIEW_M))
        if route is None:
            route = route_into(grid, b, cores[1] & free)
        if route is not None and len(route) >= 2:
            via, c = route[1:-1], route[-1]
    after_b = via[0] if len(via) else c
    before_c = via[-1] if len(via) else b
    heading_ab = math.atan2(b[1] - a[1], b[0] - a[0])
    heading_b = math.atan2(after_b[1] - b[1], after_b[0] - b[0])
    heading_c = math.atan2(c[1] - before_c[1], c[0] - before_c[0])
    places = {
        "A": (float(a[0]), float(a[1]), _radians(math.degrees(heading_ab))),
        "B": (float(b[0]), float(b[1]), _radians(math.degrees(heading_b))),
        "C": (float(c[0]), float(c[1]), _radians(math.degrees(heading_c))),
    }
    return places, [(round(float(x), 3), round(float(y), 3)) for x, y in via]


def _inner(mask: NDArray[np.bool_], grid: OccupancyGrid, depth_m: float) -> NDArray[np.bool_]:
    """The cells of ``mask`` at least ``depth_m`` inside it (the whole mask when none are)."""
    inside = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    deep = inside * grid.resolution >= depth_m
    return deep if deep.any() else mask


def _search_places(
    grid: OccupancyGrid,
    rng: np.random.Generator,
    masks: Sequence[NDArray[np.bool_]],
    marker_views: Sequence[NDArray[np.bool_]],
    cores: Sequence[NDArray[np.bool_]],
    b_allowed: NDArray[np.bool_],
    clearance: float,
) -> tuple[float, tuple[NDArray[np.float64], ...] | None]:
    """One search of :func:`_auto_places` with B drawn from ``b_allowed``: (score, (A, B, C)),
    the score ``inf`` for a C in camera 2's core, else the path's metres in camera 2's view of
    the marker, ``-inf`` for a path not drivable in straight legs (None: no places at all)."""
    free = grid.free
    b_choices = _pick_cell(grid, rng, b_allowed, clearance, count=32)
    if b_choices.shape[0] == 0:
        b_choices = _pick_cell(grid, rng, free, clearance, count=32)
    c_allowed = (cores[1] if len(cores) > 1 else ~masks[0]) & free
    view = marker_views[1] if len(marker_views) > 1 else np.zeros_like(free)
    best: tuple[float, tuple[NDArray[np.float64], ...] | None] = (-math.inf, None)
    lo, hi = PATH_LEG_RANGE
    for b in b_choices:
        c_view = _pick_cell(grid, rng, c_allowed, clearance, 200)
        c_free = _pick_cell(grid, rng, free, clearance, 200)
        a_pool = _pick_cell(grid, rng, free & ~masks[0], clearance, 400)
        a_ok = [a for a in a_pool if 2.0 <= np.hypot(*(a - b)) <= 7.0 and is_drivable(grid, np.stack([a, b]))]

        def reachable(pool: NDArray[np.float64], point: NDArray[np.float64] = b) -> list[NDArray[np.float64]]:
            return [c for c in pool if lo <= np.hypot(*(c - point)) <= hi and is_drivable(grid, np.stack([point, c]))]

        c_ok = reachable(c_view) if a_ok else []
        if c_ok:
            a = a_ok[0]
            # C away from A, so that the path does not come back where it started
            return math.inf, (a, b, max(c_ok[:50], key=lambda point: float(np.hypot(*(point - a)))))
        c_any = reachable(c_free)[:50] if a_ok else []
        if c_any:
            # the most metres in camera 2's view; ties (no leg meets it): C away from A, as above
            a = max(a_ok[:100], key=lambda point: _metres_in(grid, view, point, b))
            c = max(c_any, key=lambda point: _metres_in(grid, view, b, point) + 1e-3 * float(np.hypot(*(point - a))))
            metres = _metres_in(grid, view, a, b) + _metres_in(grid, view, b, c)
            if metres > best[0]:
                best = (metres, (a, b, c))
        if best[1] is None and a_pool.shape[0] and c_view.shape[0] + c_free.shape[0]:
            best = (-math.inf, (a_pool[0], b, np.concatenate([c_view, c_free])[0]))  # not drivable
    return best


def _segment_distance(
    points: NDArray[np.float64], p: NDArray[np.float64], q: NDArray[np.float64]
) -> NDArray[np.float64]:
    d = q - p
    t = np.clip(((points - p) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
    return np.hypot(*(points - (p + t[:, None] * d)).T)


def _away_from_path(points: NDArray[np.float64], path: NDArray[np.float64], gap: float) -> NDArray[np.bool_]:
    far = np.ones(points.shape[0], dtype=bool)
    for p, q in itertools.pairwise(path):
        far &= _segment_distance(points, p, q) >= gap
    return far


def generate_scenario(grid: OccupancyGrid, map_path: Path, seed: int, n_cameras: int = 2) -> Scenario:
    """A scenario for a map that has none: wall cameras, places A, B, C, one walker clear of the
    path and an occluder in camera 1's view — all drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    cameras = place_cameras(grid, rng, n_cameras=n_cameras)
    masks = [visible_floor_mask(m.camera(), grid) for m in cameras]
    marker_views = [visible_floor_mask(m.camera(), grid, float(DEFAULT_ROBOT.marker_height)) for m in cameras]
    places, via = _auto_places(grid, rng, masks, marker_views)
    path = np.array([places["A"][:2], places["B"][:2], *via, places["C"][:2]])
    people: list[PersonSpec] = []
    walker_radius = 0.2
    ends = _pick_cell(grid, rng, grid.free, 0.5, 400)
    clear_of_path = _away_from_path(ends, path, 0.8) if ends.shape[0] else np.zeros(0, dtype=bool)
    ends = ends[clear_of_path]
    for i in range(0, ends.shape[0] - 1, 2):
        p, q = ends[i], ends[i + 1]
        samples = p + np.linspace(0.0, 1.0, 50)[:, None] * (q - p)
        if (
            np.hypot(*(q - p)) >= 2.0
            and is_drivable(grid, np.stack([p, q]), walker_radius)
            and np.all(_away_from_path(samples, path, 0.8))
        ):
            people.append(
                PersonSpec(
                    route=((float(p[0]), float(p[1])), (float(q[0]), float(q[1]))),
                    speed=0.7,
                    radius=walker_radius,
                    height=1.75,
                    mode="pingpong",
                    start_offset=0.0,
                    pause_s=1.0,
                    colour=(60, 40, 170),
                )
            )
            break
    occluders: list[Occluder] = []
    spots = _pick_cell(grid, rng, masks[0], 0.3, 400)
    if spots.shape[0]:
        spots = spots[_away_from_path(spots, path, 0.6)]
        if spots.shape[0]:
            spot = (float(spots[0][0]), float(spots[0][1]))
            occluders.append(Occluder(id="person_in_cam1", camera="cam1", position=spot))
    return Scenario(
        map_path=map_path.resolve(),
        grid=grid,
        name=f"{grid.name} (auto, seed {seed})",
        description="Generated by coopmcl_env.world.scenario.generate_scenario.",
        places=places,
        paths={"paper": ("A", "B", *via, "C")},
        cameras=cameras,
        people=tuple(people),
        occluders=tuple(occluders),
    )


def add_cameras(scenario: Scenario, n_cameras: int, seed: int = 0) -> Scenario:
    """``scenario`` with cameras added by :func:`place_cameras` until it has ``n_cameras``: the
    new ones (``cam<k>`` after the scenario's) see no floor cell that another camera sees, so
    fewer are added where the floor has no room. The scenario's own cameras, places and paths
    stay as they are; the new cameras are drawn from ``seed``."""
    if n_cameras < 1:
        raise ValueError(f"n_cameras must be >= 1, got {n_cameras}")
    missing = n_cameras - len(scenario.cameras)
    if missing <= 0:
        return scenario
    grid = scenario.grid
    watched = np.zeros(grid.shape, dtype=bool)
    for mount in scenario.cameras:
        watched |= visible_floor_mask(mount.camera(), grid)
    try:
        added = place_cameras(grid, np.random.default_rng(seed), n_cameras=missing, watched=watched)
    except ValueError:  # no wall position left that overlooks unwatched floor
        added = ()
    taken = {mount.id for mount in scenario.cameras}
    names = (f"cam{k}" for k in itertools.count(1) if f"cam{k}" not in taken)
    renamed = tuple(replace(mount, id=next(names)) for mount in added)
    return replace(scenario, cameras=scenario.cameras + renamed)


def scenario_path_for_map(map_yaml_path: str | Path) -> Path:
    """Where a map's own scenario lives: ``<stem>.scenario.yaml`` beside the map YAML."""
    path = Path(map_yaml_path)
    return path.with_name(f"{path.stem}.scenario.yaml")


def scenario_for_map(map_yaml_path: str | Path, seed: int = 0, n_cameras: int = 2) -> Scenario:
    """The map's own scenario if it ships one, else one generated from ``seed`` (the seed is
    ignored when the scenario file exists)."""
    own = scenario_path_for_map(map_yaml_path)
    if own.is_file():
        return load_scenario(own)
    grid = load_map(map_yaml_path)
    return generate_scenario(grid, Path(map_yaml_path), seed, n_cameras=n_cameras)
