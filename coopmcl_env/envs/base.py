"""The common Gymnasium environment of coopmcl: the world, the robot's filter, one config.

:class:`CoopMCLEnv` owns reset / step / render and the observation; a task subclass
(:mod:`.localize`, :mod:`.calibrate`) overrides a few hooks — ``_reset_task`` (where the robot
starts, how its belief is initialised), ``_on_detection`` (what a camera report is used for),
``_reward_terms``, ``_is_terminated``, ``_is_truncated``, ``_task_info`` and ``_task_vector`` —
as Minigrid's ``_gen_grid`` and HighwayEnv's ``_rewards`` do.

Configuration (HighwayEnv style): :meth:`CoopMCLEnv.default_config` merged with the user's
``config=`` dict, checked once at construction. An unknown key is refused with the closest valid
key suggested (HighwayEnv users' most common complaint is a config change that silently did not
apply); a value of the wrong type or out of range is refused naming the key.

The one rule of DESIGN.md: the filter sees only messages and the robot's own models. The env
hands it the *robot's calibrated* camera models (``coopmcl_env.calibration_runs``) and never the
simulator's true cameras; the truth is read only to score (errors, success) and to render.

Expensive builds are made once per process and map and shared read-only: the scenario (keyed
by the files' content), the filter's expected-range table (cached by :class:`RangeTable` by map
content; the env holds it through :class:`SharedRangeTable` so that pickling does not copy it),
the robot's camera models, the static observation channels and, in image mode, the learned
background models.
"""

from __future__ import annotations

import copy
import difflib
import functools
import hashlib
import math
import numbers
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from coopmcl_env.assets import map_path
from coopmcl_env.envs.actions import make_action
from coopmcl_env.envs.observations import OBSERVATION_TYPES, make_observation
from coopmcl_env.world.robot import RobotConfig
from coopmcl_env.world.scenario import Scenario, load_scenario, scenario_for_map
from coopmcl_env.world.simulator import CAMERA_MODES, World, WorldConfig
from filters.geometry import wrap_angle
from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.camera_interface import CameraModel
from filters.mcl.estimates import belief_summary, sample_error
from filters.mcl.laser_models import LaserBackend, laser_model_class
from filters.messages import CameraDetection, CameraFrame, LaserScan, OdometryIncrement
from filters.perception import BackgroundModel, MarkerDetector
from filters.raycast import RangeTable

#: Keys whose value is a free-form dict checked elsewhere (``filter`` by ``MCLConfig.from_dict``),
#: merged key by key over the defaults' (or a variant's) dict.
_FREE_FORM = frozenset({"filter"})
#: Keys whose default is ``None`` and the types they accept otherwise.
_NULLABLE: dict[str, tuple[type, ...]] = {
    "scenario": (str,),
    "cameras.ids": (list, tuple),
    "cameras.cache_dir": (str,),
    "cameras.calibration_dir": (str,),
    "start.pose": (list, tuple),
    "calibration.camera": (str,),
}


# ---------------------------------------------------------------------- configuration
def base_default_config() -> dict[str, Any]:
    """The configuration every coopmcl environment shares (see :class:`CoopMCLEnv`)."""
    return {
        "map": "office",
        "scenario": None,
        "scenario_seed": 0,
        "n_cameras": 2,
        "dt": 0.1,
        "action_repeat": 1,
        "time_limit": 60.0,
        "particles": 400,
        "laser_beams": 60,
        "filter": {},
        "world": {"people": True, "occluders": False, "lighting_sigma": 0.08},
        "cameras": {
            "enabled": True,
            "ids": None,
            "mode": "geometric",
            "positive": True,
            "negative": True,
            "occlusion": True,
            "max_cameras": 2,
            "calibration_dir": None,
            "calibration_seed": 0,
            "cache_dir": None,
        },
        "action": {
            "type": "discrete",
            "linear_speed": 0.3,
            "angular_speed": 0.8,
            "actions": [[1.0, 0.0], [1.0, 0.5], [1.0, -0.5], [0.0, 1.0], [0.0, -1.0]],
        },
        "observation": {"type": "belief", "raster_size": 64, "headings": 4, "laser_beams": 32},
        "reward": {"entropy": 1.0, "step_cost": 0.0, "collision": 1.0, "success": 0.0},
        "success": {"position_m": 0.5, "heading_deg": 30.0, "spread_m": 0.5},
        "start": {"pose": None},
        "render": {"pixels_per_metre": 30, "camera_insets": True},
    }


def _dotted_keys(tree: Mapping[str, Any], prefix: str = "") -> list[str]:
    out = []
    for key, value in tree.items():
        path = f"{prefix}{key}"
        out.append(path)
        if isinstance(value, Mapping) and key not in _FREE_FORM:
            out.extend(_dotted_keys(value, f"{path}."))
    return out


def _suggestion(key: str, level: Mapping[str, Any], root: Mapping[str, Any]) -> str:
    close = difflib.get_close_matches(key, list(level), n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]!r}?"
    # A key given at the wrong level ("positive" for "cameras.positive"), or a typo of one.
    paths = _dotted_keys(root)
    leaves = {p.rsplit(".", 1)[-1]: p for p in paths}
    close = difflib.get_close_matches(key, list(leaves), n=1, cutoff=0.6)
    if close:
        return f"; did you mean {leaves[close[0]]!r}?"
    return f"; valid keys here: {sorted(level)}"


def merge_config(
    base: Mapping[str, Any],
    user: Mapping[str, Any] | None,
    schema: Mapping[str, Any] | None = None,
    where: str = "",
    root: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """``base`` overridden by ``user``, recursively; unknown keys and wrong types refused.

    ``schema`` (default: ``base``) holds the defaults the types are checked against: a value must
    have its default's type (an int is accepted for a float, a list or tuple for a list); keys
    whose default is ``None`` accept the types in ``_NULLABLE``.
    """
    schema = base if schema is None else schema
    root = schema if root is None else root
    out = copy.deepcopy(dict(base))
    if user is None:
        return out
    if not isinstance(user, Mapping):
        raise ValueError(f"config{'.' + where if where else ''} must be a dict, got {type(user).__name__}")
    for key, value in user.items():
        name = f"{where}.{key}" if where else str(key)
        if key not in schema:
            raise ValueError(f"unknown config key {name!r}{_suggestion(str(key), schema, root)}")
        default = schema[key]
        if isinstance(default, Mapping) and key not in _FREE_FORM:
            out[key] = merge_config(base[key], value, default, name, root)
        elif key in _FREE_FORM:
            # checked elsewhere, key by key over the base's: a user's {"alpha1": 0.1} keeps
            # what a default or variant set there (CoopMCL-Calibrate-v0's recovery: False)
            out[key] = {**out[key], **copy.deepcopy(dict(_checked_value(name, value, default)))}
        else:
            out[key] = _checked_value(name, value, default)
    return out


def _checked_value(name: str, value: Any, default: Any) -> Any:
    def fail(expected: str) -> ValueError:
        return ValueError(f"config key {name!r} must be {expected}, got {value!r}")

    if default is None:
        allowed = _NULLABLE.get(name)
        if value is None:
            return None
        if allowed is not None and not isinstance(value, allowed):
            raise fail(f"None or {' / '.join(t.__name__ for t in allowed)}")
        return list(value) if isinstance(value, tuple) else value
    if isinstance(default, bool):
        if not isinstance(value, (bool, np.bool_)):
            raise fail("True or False")
        return bool(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral):
            raise fail("an integer")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(float(value)):
            raise fail("a finite number")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise fail("a string")
        return value
    if isinstance(default, (list, tuple)):
        if not isinstance(value, (list, tuple)):
            raise fail("a list")
        return copy.deepcopy(list(value))
    if isinstance(default, Mapping):
        if not isinstance(value, Mapping):
            raise fail("a dict")
        return copy.deepcopy(dict(value))
    return value


def _positive(cfg: Mapping[str, Any], dotted: str, integer: bool = False, minimum: float = 0.0) -> None:
    value: Any = cfg
    for part in dotted.split("."):
        value = value[part]
    if not value > minimum:
        kind = "an integer" if integer else "a number"
        raise ValueError(f"config key {dotted!r} must be {kind} > {minimum}, got {value!r}")


# ---------------------------------------------------------------------- shared builds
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
        from filters.cameras import CalibratedCamera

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
    try:
        from coopmcl_env.calibration_runs import robot_camera_models
    except ImportError as exc:  # pragma: no cover - until the calibration module exists
        raise RuntimeError(
            "the robot's calibrated camera models come from coopmcl_env.calibration_runs.robot_camera_models, "
            f"which cannot be imported ({exc}); pass camera_models= to the env or set cameras.enabled=False"
        ) from exc
    models = dict(robot_camera_models(scenario, seed=seed, cache_dir=cache_dir, camera_mode=camera_mode))
    with _LOCK:
        return _CAMERA_MODELS.setdefault(key, models)


class RobotPerception:
    """Image mode: what the robot runs on one camera's frames — the marker detector and a
    background model that learned the empty scene (frames of the room without people or robot,
    as the robot's team would record them once). The background model is frozen after learning
    (``learning_rate_after=0``), so one instance is shared by every env of the process."""

    LEARN_FRAMES = 40

    def __init__(self, camera: Any, seed: int) -> None:
        shape = (camera.height, camera.width)
        self.detector = MarkerDetector(image_shape=shape)
        self.background = BackgroundModel(shape)
        rng = np.random.default_rng(np.random.SeedSequence([seed, 0x6267]))
        for k in range(self.LEARN_FRAMES):
            gain = 1.0 + 0.08 * rng.standard_normal()
            self.background.learn(camera.render(None, None, stamp=3.0 * k, rng=rng, lighting=max(gain, 0.5)))

    def detect(self, frame: CameraFrame, need_foreground: bool) -> CameraDetection:
        marker = self.detector.detect(frame.image)
        foreground = None
        if marker is None and need_foreground:
            # The model is frozen, so the mask is a function of the frame alone: it is computed
            # only if the filter folds this "not seen" in (its update gate may hold it back).
            foreground = functools.partial(self.background.foreground, frame.image)
        pixel = None if marker is None else np.asarray(marker.pixel, dtype=np.float64)
        confidence = 0.0 if marker is None else float(marker.confidence)
        return CameraDetection(frame.camera_id, frame.stamp, frame.arrival_stamp, pixel, confidence, foreground)


_PERCEPTION: dict[tuple[Any, ...], RobotPerception] = {}


def shared_perception(env: CoopMCLEnv, camera_id: str) -> RobotPerception:
    """The process-wide :class:`RobotPerception` of one camera of the env's scenario."""
    camera = env.world.cameras[camera_id]
    key = (env._scenario_key, camera_id, env.world.config.texture_seed)
    with _LOCK:
        cached = _PERCEPTION.get(key)
    if cached is None:
        cached = RobotPerception(camera, seed=env.world.config.texture_seed)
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


# ---------------------------------------------------------------------- the robot's side
@dataclass(frozen=True)
class RobotState:
    """What the robot itself knows at this step — for scripted policies that plan on the robot's
    own models (returned by :meth:`CoopMCLEnv.robot_state`). Never the world's truth: no true
    pose, no true camera, no simulator object; everything here is computed from the robot's
    messages and its own models, so a policy that uses it could run on the real robot.

    ``particles`` (N, 3) and ``weights`` (N,) are read-only copies of the filter's belief;
    ``grid`` the map the robot knows; ``cameras`` its *calibrated* camera models
    (:class:`filters.mcl.camera_interface.CameraModel`, e.g. :class:`filters.cameras.CalibratedCamera`);
    ``filter_config`` its filter's settings (beam-model parameters, bins); ``scan`` the latest
    laser scan it received (None before the first); ``frames_now`` the cameras that reported a
    frame in this step and ``detections`` the marker pixel each camera's latest report gave (None:
    the latest frame did not see the marker; a camera without any report is absent);
    ``commands`` the (v, ω) of each discrete action (None for a continuous action space) and
    ``command_scale`` the (linear, angular) speeds a continuous action in [−1, 1] is scaled by;
    ``step_s`` the duration of one env step; ``robot_radius`` the robot's own size;
    ``places`` / ``paths`` the named places of the map and its named paths as (K, 2) waypoints
    (annotations the robot is given, e.g. the paper's A → B → C); ``task`` task-specific
    robot-side state (Calibrate: the camera being calibrated and the pair collector holding the
    robot's *estimated* positions and marker pixels — read it, do not change it).
    """

    time: float
    particles: NDArray[np.float64]
    weights: NDArray[np.float64]
    grid: Any
    cameras: Mapping[str, CameraModel]
    camera_ids: tuple[str, ...]
    filter_config: MCLConfig
    scan: LaserScan | None
    frames_now: frozenset[str]
    detections: Mapping[str, NDArray[np.float64] | None]
    commands: tuple[tuple[float, float], ...] | None
    command_scale: tuple[float, float]
    step_s: float
    robot_radius: float
    places: Mapping[str, tuple[float, float, float]]
    paths: Mapping[str, NDArray[np.float64]]
    task: Mapping[str, Any] = field(default_factory=dict)


def _readonly_copy(a: NDArray[Any]) -> NDArray[Any]:
    out = np.array(a, copy=True)
    out.flags.writeable = False
    return out


# ---------------------------------------------------------------------- the env
class CoopMCLEnv(gym.Env):
    """Base of the coopmcl environments (not registered itself): see :mod:`.localize`.

    Args:
        config: overrides of :meth:`default_config` (nested dicts merge key by key).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        variant: the registered id's own config (``registration.ENV_SPECS``), applied before
            ``config``, so that a user's config adds to a variant instead of replacing it.
        camera_models: the robot's calibrated camera models by id, to use instead of the cached
            self-calibration (``coopmcl_env.calibration_runs``); they must implement
            :class:`filters.mcl.camera_interface.CameraModel`. Not part of the spec (not JSON).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        config: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        camera_models: Mapping[str, CameraModel] | None = None,
        variant: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.config = self.configure(config, variant)
        self._given_camera_models = None if camera_models is None else dict(camera_models)
        self._build()

    # ------------------------------------------------------------------ configuration
    @classmethod
    def default_config(cls) -> dict[str, Any]:
        """Every key with its default; subclasses extend it."""
        return base_default_config()

    @classmethod
    def configure(cls, config: Mapping[str, Any] | None, variant: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """``default_config()`` ← ``variant`` (a registered id's config) ← ``config``, checked
        once (raises ``ValueError``)."""
        defaults = cls.default_config()
        cfg = merge_config(merge_config(defaults, variant), config, schema=defaults)
        cls._check_config(cfg)
        return cfg

    @classmethod
    def _check_config(cls, cfg: dict[str, Any]) -> None:
        for key in (
            "dt",
            "time_limit",
            "action.linear_speed",
            "action.angular_speed",
            "success.position_m",
            "success.heading_deg",
            "success.spread_m",
            "render.pixels_per_metre",
        ):
            _positive(cfg, key)
        for key in (
            "action_repeat",
            "particles",
            "laser_beams",
            "n_cameras",
            "observation.headings",
            "observation.laser_beams",
            "cameras.max_cameras",
        ):
            _positive(cfg, key, integer=True)
        if cfg["observation"]["raster_size"] < 8:
            raise ValueError(
                f"config key 'observation.raster_size' must be >= 8, got {cfg['observation']['raster_size']}"
            )
        if cfg["cameras"]["mode"] not in CAMERA_MODES:
            raise ValueError(f"config key 'cameras.mode' must be one of {CAMERA_MODES}, got {cfg['cameras']['mode']!r}")
        if cfg["observation"]["type"] not in OBSERVATION_TYPES:
            raise ValueError(
                f"config key 'observation.type' must be one of {sorted(OBSERVATION_TYPES)}, "
                f"got {cfg['observation']['type']!r}"
            )
        for key in ("n_particles", "laser_beams"):
            if key in cfg["filter"]:
                raise ValueError(
                    f"config key 'filter.{key}': set it with the top-level key "
                    f"{'particles' if key == 'n_particles' else 'laser_beams'!r} instead"
                )
        ids = cfg["cameras"]["ids"]
        if ids is not None and not all(isinstance(i, str) for i in ids):
            raise ValueError(f"config key 'cameras.ids' must be None or a list of camera ids, got {ids!r}")
        pose = cfg["start"]["pose"]
        if pose is not None and (len(pose) != 3 or not all(isinstance(v, numbers.Real) for v in pose)):
            raise ValueError(f"config key 'start.pose' must be None or [x, y, theta], got {pose!r}")
        for key, value in cfg["reward"].items():
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ValueError(f"config key 'reward.{key}' must be a number, got {value!r}")
        MCLConfig.from_dict({"n_particles": cfg["particles"], "laser_beams": cfg["laser_beams"], **cfg["filter"]})

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        c = self.config
        cams = c["cameras"]
        self.scenario, self._scenario_key = shared_scenario(c["map"], c["scenario"], c["scenario_seed"], c["n_cameras"])
        robot = RobotConfig(dt=c["dt"])
        for name, value, limit in (
            ("action.linear_speed", c["action"]["linear_speed"], robot.max_linear_speed),
            ("action.angular_speed", c["action"]["angular_speed"], robot.max_angular_speed),
        ):
            if value > limit:
                raise ValueError(f"config key {name!r} = {value} exceeds the robot's limit {limit}")
        world_config = WorldConfig(
            dt=c["dt"],
            robot=robot,
            camera_mode=cams["mode"],
            people=c["world"]["people"],
            occluders=c["world"]["occluders"],
            cameras=None if cams["ids"] is None else tuple(cams["ids"]),
            lighting_sigma=c["world"]["lighting_sigma"],
        )
        self.world = World(self.scenario, world_config)
        self.camera_ids: tuple[str, ...] = tuple(self.world.cameras)
        if len(self.camera_ids) > cams["max_cameras"]:
            raise ValueError(
                f"scenario {self.scenario.name!r} has {len(self.camera_ids)} cameras but cameras.max_cameras is "
                f"{cams['max_cameras']}: raise it or choose cameras with cameras.ids"
            )
        self.robot_cameras: dict[str, CameraModel] = self._robot_camera_models()
        mcl_config = MCLConfig.from_dict(
            {"n_particles": c["particles"], "laser_beams": c["laser_beams"], **c["filter"]}
        )
        expected = None
        if laser_model_class(mcl_config.laser_model).backend is LaserBackend.RANGE_TABLE:
            expected = SharedRangeTable(
                self.scenario.grid, world_config.laser.max_range, mcl_config.range_table_headings
            )
        self.filter = CoopMCL(self.scenario.grid, mcl_config, cameras=self.robot_cameras, expected_ranges=expected)
        self._perception = self._build_perception()
        self.action_type = make_action(c["action"], robot)
        self.action_space = self.action_type.space()
        self.observation_type = make_observation(self, c["observation"])
        self.observation_space = self.observation_type.space()
        self._renderer: Any = None
        self._free_area = float(np.count_nonzero(self.scenario.grid.free)) * self.scenario.grid.resolution**2
        bins = self.filter.config
        n_theta = max(1, round(2 * math.pi / bins.entropy_bin_theta))
        self.entropy_min = math.log(bins.entropy_bin_xy**2 * 2 * math.pi / n_theta)
        # A histogram of N particles cannot exceed log N + log V: the uniform belief's entropy as
        # the estimator sees it is the smaller of that and log(2π·A_free).
        self.entropy_max = min(
            math.log(2 * math.pi * self._free_area), math.log(mcl_config.n_particles) + self.entropy_min
        )
        self._clear_episode()

    def _robot_cameras_wanted(self) -> tuple[str, ...]:
        """Cameras whose calibrated model the filter uses (all world cameras when enabled)."""
        return self.camera_ids if self.config["cameras"]["enabled"] else ()

    def _robot_camera_models(self) -> dict[str, CameraModel]:
        wanted = self._robot_cameras_wanted()
        if not wanted:
            return {}
        cams = self.config["cameras"]
        if self._given_camera_models is not None:
            models = self._given_camera_models
        else:
            models = shared_camera_models(
                self.scenario,
                self._scenario_key,
                cams["calibration_seed"],
                cams["cache_dir"],
                cams["mode"],
                cams["calibration_dir"],
            )
        missing = [cid for cid in wanted if cid not in models]
        if missing:
            raise ValueError(f"no calibrated camera model for camera(s) {missing} (models given for {sorted(models)})")
        out = {}
        for cid in wanted:
            model = models[cid]
            if not isinstance(model, CameraModel):
                raise ValueError(f"camera model {cid!r} does not implement filters.mcl.camera_interface.CameraModel")
            out[cid] = model
        return out

    def _build_perception(self) -> dict[str, Any]:
        """Image mode: the robot's marker detector and learned background model per camera."""
        if self.config["cameras"]["mode"] != "image":
            return {}
        return {cid: shared_perception(self, cid) for cid in self._perception_cameras()}

    def _perception_cameras(self) -> tuple[str, ...]:
        return tuple(self.robot_cameras)

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_perception"] = None  # OpenCV background models do not pickle; rebuilt from the cache
        state["_renderer"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._perception = self._build_perception()

    # ------------------------------------------------------------------ episode state
    def _clear_episode(self) -> None:
        n = len(self.camera_ids)
        self.time = 0.0
        self.steps = 0
        self.collisions = 0
        self.collided = False
        self.last_command = (0.0, 0.0)
        self.last_scan: LaserScan | None = None
        self.cam_frame_now = np.zeros(n, dtype=bool)
        self.cam_detected = np.zeros(n, dtype=bool)
        self.cam_last_positive = np.full(n, -math.inf)
        self.entropy = self.entropy_max
        self.estimate_mean = np.zeros(3)
        self._pose_errors: tuple[float, float] | None = None
        self.estimate_cov = np.eye(3)
        self.ess = 0.0
        self.weights = np.zeros(0)
        self.last_reward_terms: dict[str, float] = {}
        self.last_frames: dict[str, NDArray[np.uint8]] = {}
        self.cam_last_pixel: dict[str, NDArray[np.float64]] = {}
        self.travelled = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        options = {} if options is None else dict(options)
        unknown = set(options) - {"pose"}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; known: ['pose']")
        self._clear_episode()
        pose = options.get("pose", self.config["start"]["pose"])
        messages = self.world.reset(self.np_random, None if pose is None else np.asarray(pose, dtype=np.float64))
        self._reset_task(options)
        self._process(messages)
        self._refresh_belief()
        self._after_reset()
        obs = self.observation_type.observe()
        info = self._info()
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        v, w = self.action_type.command(action)
        entropy_before = self.entropy
        self.collided = False
        self.cam_frame_now[:] = False
        travelled = 0.0
        for _ in range(self.config["action_repeat"]):
            result = self.world.step(v, w)
            self.collided |= bool(result.collided)
            travelled += result.travelled
            self._process(result.messages)
        self.time = self.world.time
        self.steps += 1
        self.collisions += int(self.collided)
        self.last_command = (v, w)
        self.travelled = travelled
        self._refresh_belief()
        terminated = self._is_terminated()
        truncated = (not terminated) and self._is_truncated()
        terms = self._reward_terms(entropy_before, terminated)
        self.last_reward_terms = terms
        reward = float(sum(terms.values()))
        obs = self.observation_type.observe()
        info = self._info()
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ messages → filter
    def _process(self, messages: tuple[Any, ...]) -> None:
        f = self.filter
        for message in messages:
            if isinstance(message, OdometryIncrement):
                f.predict(message)
                self._on_odometry(message)
            elif isinstance(message, LaserScan):
                self.last_scan = message
                f.update_laser(message)
            elif isinstance(message, CameraFrame):
                self.last_frames[message.camera_id] = message.image
                detection = self._frame_to_detection(message)
                if detection is not None:
                    self._on_detection(detection)
            elif isinstance(message, CameraDetection):
                self._on_detection(message)

    def _frame_to_detection(self, frame: CameraFrame) -> CameraDetection | None:
        """Image mode: the robot's own perception turns a frame into a detection (marker pixel,
        and the foreground mask only when a negative update will use it)."""
        perception = self._perception.get(frame.camera_id)
        if perception is None:
            return None
        return perception.detect(frame, need_foreground=self._wants_foreground(frame.camera_id))

    def _wants_foreground(self, camera_id: str) -> bool:
        cams = self.config["cameras"]
        return bool(cams["negative"] and cams["occlusion"] and camera_id in self.robot_cameras)

    def _note_detection(self, detection: CameraDetection) -> None:
        index = self.camera_ids.index(detection.camera_id)
        self.cam_frame_now[index] = True
        self.cam_detected[index] = detection.detected
        if detection.detected:
            self.cam_last_positive[index] = float(detection.stamp)
            self.cam_last_pixel[detection.camera_id] = np.asarray(detection.marker_pixel, dtype=np.float64)

    def _on_detection(self, detection: CameraDetection) -> None:
        """Fold a camera's report into the belief, as far as the config allows."""
        self._note_detection(detection)
        model = self.robot_cameras.get(detection.camera_id)
        if model is None:
            return
        cams = self.config["cameras"]
        # The filter was built with these very models: let it look the camera up itself rather
        # than check a handed-in model against the CameraModel protocol on every frame.
        if self.filter.cameras.get(detection.camera_id) is model:
            model = None
        if detection.detected:
            if cams["positive"]:
                self.filter.update_detection(detection, model)
        elif cams["negative"]:
            if not cams["occlusion"] and detection.foreground is not None:
                detection = CameraDetection(
                    detection.camera_id, detection.stamp, detection.arrival_stamp, None, detection.confidence, None
                )
            self.filter.update_detection(detection, model)

    def _refresh_belief(self) -> None:
        """Estimate, covariance, entropy and N_eff once per step, from one weight vector (the
        filter's estimators fused into one compiled pass: :func:`filters.mcl.estimates.belief_summary`)."""
        f = self.filter
        w = f.weights
        self.weights = w
        summary = belief_summary(f.poses, w, f.config.entropy_bin_xy, f.config.entropy_bin_theta)
        self.estimate_mean, self.estimate_cov = summary.mean, summary.cov
        self._pose_errors = None
        self.entropy, self.ess = summary.entropy, summary.ess

    # ------------------------------------------------------------------ the robot's side
    def robot_state(self) -> RobotState:
        """The robot's own state and models (:class:`RobotState`) — the one accessor through which
        scripted policies may look past the Gym observation. It exposes the belief, the map, the
        calibrated cameras and the latest sensor reports, never the world's truth."""
        f = self.filter
        detections: dict[str, NDArray[np.float64] | None] = {}
        for k, cid in enumerate(self.camera_ids):
            if cid in self.cam_last_pixel or self.cam_frame_now[k] or self.cam_detected[k]:
                pixel = self.cam_last_pixel.get(cid) if self.cam_detected[k] else None
                detections[cid] = None if pixel is None else _readonly_copy(pixel)
        action = self.action_type
        commands = tuple(action.commands) if hasattr(action, "commands") else None
        speeds = (float(self.config["action"]["linear_speed"]), float(self.config["action"]["angular_speed"]))
        scenario = self.scenario
        return RobotState(
            time=float(self.time),
            particles=_readonly_copy(f.poses),
            weights=_readonly_copy(self.weights if self.weights.size == f.n_particles else f.weights),
            grid=scenario.grid,
            cameras=dict(self.robot_cameras),
            camera_ids=tuple(self.camera_ids),
            filter_config=f.config,
            scan=self.last_scan,
            frames_now=frozenset(cid for k, cid in enumerate(self.camera_ids) if self.cam_frame_now[k]),
            detections=detections,
            commands=commands,
            command_scale=speeds,
            step_s=float(self.config["dt"] * self.config["action_repeat"]),
            robot_radius=float(self.world.config.robot.radius),
            places={name: tuple(float(v) for v in pose) for name, pose in scenario.places.items()},
            paths={name: _readonly_copy(scenario.path_points(name)) for name in scenario.paths},
            task=self._robot_task_state(),
        )

    def _robot_task_state(self) -> dict[str, Any]:
        """Task-specific robot-side state for :meth:`robot_state` (none here; the Calibrate task
        overrides it with its camera and the robot's own pair collector)."""
        return {}

    # ------------------------------------------------------------------ scoring (truth)
    def pose_errors(self) -> tuple[float, float]:
        """(position error m, heading error rad) of the estimate against the truth."""
        if self._pose_errors is None:  # once per step: termination, success and info all ask
            true = self.world.true_pose
            err = float(math.hypot(self.estimate_mean[0] - true[0], self.estimate_mean[1] - true[1]))
            self._pose_errors = (err, abs(float(wrap_angle(self.estimate_mean[2] - true[2]))))
        return self._pose_errors

    @property
    def spread(self) -> float:
        """RMS distance (m) of the particles from their mean: how concentrated the belief is."""
        return float(math.sqrt(max(self.estimate_cov[0, 0] + self.estimate_cov[1, 1], 0.0)))

    def is_localized(self) -> bool:
        s = self.config["success"]
        err, heading = self.pose_errors()
        return err <= s["position_m"] and heading <= math.radians(s["heading_deg"]) and self.spread <= s["spread_m"]

    def _info(self) -> dict[str, Any]:
        err, heading = self.pose_errors()
        true = self.world.true_pose
        info = {
            "is_success": self._is_success(),
            "pose_error_m": err,
            "heading_error_deg": math.degrees(heading),
            "sample_error_m": sample_error(self.filter.poses, self.weights, true[:2]),
            "spread_m": self.spread,
            "entropy": self.entropy,
            "ess": self.ess,
            "time_s": self.time,
            "collisions": self.collisions,
            "collided": self.collided,
            "reward_terms": dict(self.last_reward_terms),
        }
        info.update(self._task_info())
        return info

    # ------------------------------------------------------------------ hooks
    def _reset_task(self, options: dict[str, Any]) -> None:
        """Initialise the belief for the task (default: global localization)."""
        self.filter.reset_global(self.np_random)

    def _on_odometry(self, increment: OdometryIncrement) -> None:
        """Called after the filter's prediction with each odometry increment."""

    def view_channel(self, size: int) -> NDArray[np.uint8] | None:
        """A task's replacement for the raster's camera-view channel (None: keep the static one)."""
        return None

    def _after_reset(self) -> None:
        """Called once the first messages are processed (e.g. to reset a task's counters)."""

    def _reward_terms(self, entropy_before: float, terminated: bool) -> dict[str, float]:
        r = self.config["reward"]
        return {
            "entropy": r["entropy"] * (entropy_before - self.entropy),
            "step_cost": -r["step_cost"],
            "collision": -r["collision"] * float(self.collided),
            "success": r["success"] * float(terminated and self._is_success()),
        }

    def _is_success(self) -> bool:
        return self.is_localized()

    def _is_terminated(self) -> bool:
        return self.is_localized()

    def _is_truncated(self) -> bool:
        return self.time >= self.config["time_limit"] - 1e-9

    def _task_info(self) -> dict[str, Any]:
        return {}

    def task_vector_size(self) -> int:
        """Length of the task-specific observation vector (0: none)."""
        return 0

    def task_vector(self) -> NDArray[np.float32]:
        return np.zeros(0, dtype=np.float32)

    # ------------------------------------------------------------------ rendering
    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self._renderer is None:
            from coopmcl_env.envs.rendering import Renderer

            self._renderer = Renderer(self)
        frame = self._renderer.frame()
        if self.render_mode == "human":
            self._renderer.show(frame)
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
