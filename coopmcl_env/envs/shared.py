"""Builds shared by every environment of a process: made once per map, then read-only.

The scenario (keyed by its files' content), the robot's calibrated camera models, each camera's
perception pipeline (in image mode: a learned, frozen background model) and the filter's
expected-range table (cached by :class:`RangeTable` by map content and held through
:class:`SharedRangeTable`, so that pickling an env does not copy it).
"""

from __future__ import annotations

import hashlib
import threading
from pathlib import Path
from typing import Any

import numpy as np

from coopmcl_env.assets import map_path
from coopmcl_env.calibration_runs import robot_camera_models
from coopmcl_env.world.scenario import Scenario, load_scenario, scenario_for_map
from coopmcl_env.world.simulator import World
from filters.cameras import CalibratedCamera
from filters.mcl.camera_interface import CameraModel
from filters.perception import CameraPerception
from filters.raycast import RangeTable

_LOCK = threading.Lock()
_SCENARIOS: dict[tuple[Any, ...], Scenario] = {}
_CAMERA_MODELS: dict[tuple[Any, ...], dict[str, CameraModel]] = {}


def _file_digest(path: Path) -> str:
    """Content hash of a map/scenario YAML and the image it names (what a cache key must see)."""
    h = hashlib.blake2b(digest_size=16)
    h.update(path.read_bytes())
    for sibling in sorted(path.parent.glob(f"{path.stem.split('.')[0]}*")):
        if sibling.is_file() and sibling.suffix.lower() in {".pgm", ".png", ".yaml", ".yml"}:
            h.update(sibling.name.encode())
            h.update(sibling.read_bytes())
    return h.hexdigest()


def shared_scenario(map_name: str, scenario: str | None, seed: int, n_cameras: int) -> tuple[Scenario, tuple]:
    """The scenario (loaded, or generated for a map without one) and its cache key."""
    if scenario is not None:
        path = Path(scenario)
        if not path.is_file():
            raise FileNotFoundError(f"config key 'scenario': scenario file {scenario!r} does not exist")
        key: tuple[Any, ...] = ("file", str(path.resolve()), _file_digest(path))
    else:
        path = map_path(map_name)
        key = ("map", str(path.resolve()), _file_digest(path), int(seed), int(n_cameras))
    with _LOCK:
        cached = _SCENARIOS.get(key)
    if cached is None:
        cached = load_scenario(path) if scenario is not None else scenario_for_map(path, seed, n_cameras)
        with _LOCK:
            cached = _SCENARIOS.setdefault(key, cached)
    return cached, key


def shared_camera_models(
    scenario: Scenario,
    scenario_key: tuple,
    seed: int,
    cache_dir: str | None,
    camera_mode: str,
    calibration_dir: str | None = None,
) -> dict[str, CameraModel]:
    """The robot's calibrated camera models of a scenario, cached per process: loaded from
    ``calibration_dir`` (``<camera id>.json`` files of :class:`filters.cameras.CalibratedCamera`)
    when given, else the robot's self-calibration (``coopmcl_env.calibration_runs``, cached on
    disk by it). Never the simulator's true cameras."""
    key = (scenario_key, int(seed), cache_dir, camera_mode, calibration_dir)
    with _LOCK:
        cached = _CAMERA_MODELS.get(key)
    if cached is not None:
        return cached
    if calibration_dir is not None:
        folder = Path(calibration_dir)
        if not folder.is_dir():
            raise FileNotFoundError(f"config key 'cameras.calibration_dir': no such folder {calibration_dir!r}")
        loaded: dict[str, CameraModel] = {}
        for spec in scenario.cameras:
            path = folder / f"{spec.id}.json"
            if path.is_file():
                loaded[spec.id] = CalibratedCamera.load(path, scenario.grid)
        with _LOCK:
            return _CAMERA_MODELS.setdefault(key, loaded)
    models = dict(robot_camera_models(scenario, seed=seed, cache_dir=cache_dir, camera_mode=camera_mode))
    with _LOCK:
        return _CAMERA_MODELS.setdefault(key, models)


#: Frames of each camera's empty scene the robot's background model learns from.
BACKGROUND_FRAMES = 30

_PERCEPTION: dict[tuple[Any, ...], CameraPerception] = {}


def shared_perception(world: World, scenario_key: tuple, camera_id: str) -> CameraPerception:
    """Image mode: the robot's perception of one camera (:class:`CameraPerception`), its
    background model learned from :data:`BACKGROUND_FRAMES` frames of the camera's empty scene —
    frames the robot's team records once, so they are drawn from a generator of their own, not
    from an episode's. The model is frozen after learning, so one instance serves every env and
    run of the process."""
    config = world.config
    key = (scenario_key, camera_id, config.texture_seed, config.lighting_sigma)
    with _LOCK:
        cached = _PERCEPTION.get(key)
    if cached is None:
        camera = world.cameras[camera_id]
        cached = CameraPerception(camera_id, (camera.height, camera.width))
        rng = np.random.default_rng(np.random.SeedSequence([config.texture_seed, 0x6267]))
        for image in world.empty_scene_frames(camera_id, BACKGROUND_FRAMES, rng=rng):
            cached.learn_background(image)
        with _LOCK:
            cached = _PERCEPTION.setdefault(key, cached)
    return cached


class SharedRangeTable:
    """The filter's expected-range backend, by reference: it looks up the process-wide
    :class:`RangeTable` for the map (built once, read-only) on first use, and pickles as the
    grid and parameters only — so a pickled env is megabytes, not the table's ~80 MiB."""

    def __init__(self, grid: Any, max_range: float, n_headings: int) -> None:
        self.grid = grid
        self.max_range = float(max_range)
        self.n_headings = int(n_headings)
        self._table: RangeTable | None = None

    def _get(self) -> RangeTable:
        if self._table is None:
            self._table = RangeTable.for_grid(self.grid, self.max_range, self.n_headings)
        return self._table

    def ranges(self, poses: Any, beam_angles: Any, out: Any = None) -> Any:
        return self._get().ranges(poses, beam_angles, out=out)

    @property
    def range_table(self) -> RangeTable:
        """The table itself: the beam model reads it in its fused pass (no (N, B) ranges)."""
        return self._get()

    def __getstate__(self) -> dict[str, Any]:
        return {"grid": self.grid, "max_range": self.max_range, "n_headings": self.n_headings, "_table": None}

