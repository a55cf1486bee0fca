"""The common Gymnasium environment of coopmcl: the world, the robot, one config.

:class:`CoopMCLEnv` owns reset / step / render and the observation; a task subclass
(:mod:`.localize`, :mod:`.calibrate`) overrides a few hooks — ``_reset_task`` (where the robot
starts, how its belief is initialised), ``on_odometry`` / ``on_detection`` (what the task does
with the robot's reports, as a :class:`filters.runtime.RuntimeListener`), ``_reward_terms``,
``_is_terminated``, ``_is_truncated``, ``_task_info`` and ``task_vector`` — as Minigrid's
``_gen_grid`` and HighwayEnv's ``_rewards`` do. The config framework is :mod:`.config`; the
builds every env of a process shares are :mod:`.shared`.

The robot is a :class:`filters.runtime.RobotRuntime`: its filter, built with the robot's
*calibrated* camera models (``coopmcl_env.calibration_runs``), never the simulator's true
cameras, and in image mode each camera's perception pipeline. The world's messages go to it and
nowhere else; the truth is read only to score (errors, success) and to render.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import numbers
from collections.abc import Iterator, Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from coopmcl_env.assets import map_path
from coopmcl_env.envs.actions import make_action
from coopmcl_env.envs.config import base_default_config, merge_config, require_positive
from coopmcl_env.envs.observations import (
    OBSERVATION_TYPES,
    BeliefSnapshot,
    ObservationContext,
    make_observation,
)
from coopmcl_env.envs.shared import SharedRangeTable, shared_camera_models, shared_perception, shared_scenario
from coopmcl_env.world.faults import FaultConfig, fault_info
from coopmcl_env.world.laser import LaserConfig
from coopmcl_env.world.robot import RobotConfig
from coopmcl_env.world.scenario import scenario_path_for_map
from coopmcl_env.world.simulator import CAMERA_MODES, World, WorldConfig, WorldStep
from filters.geometry import wrap_angle
from filters.mcl import CoopMCL, MCLConfig
from filters.mcl.camera_interface import CameraModel
from filters.mcl.estimates import BeliefSummary, belief_summary, sample_error
from filters.mcl.laser_models import LaserBackend, laser_model_class
from filters.messages import LaserScan
from filters.perception import CameraPerception
from filters.robot_state import RobotState, readonly_copy
from filters.runtime import EvidenceSwitches, RobotRuntime, RuntimeListener

#: Bounds of the belief raster's side (cells): below, the CNN has nothing to see; above, one
#: observation takes gigabytes.
MIN_RASTER_SIZE, MAX_RASTER_SIZE = 8, 512
#: The longest tick (s) the motion and sensor models are meant for, and the most ticks an
#: episode may have (both keep one step and one episode finite).
MAX_DT_S = 1.0
MAX_EPISODE_TICKS = 1_000_000
#: The most particles a filter may hold (its arrays then take a few hundred megabytes).
MAX_PARTICLES = 1_000_000


# ---------------------------------------------------------------------- the env
class CoopMCLEnv(gym.Env, RuntimeListener):
    """Base of the coopmcl environments (not registered itself): see :mod:`.localize`.

    Args:
        config: overrides of :meth:`default_config` (nested dicts merge key by key).
        render_mode: ``None``, ``"rgb_array"`` or ``"human"``.
        variant: the registered id's own config (``registration.ENV_SPECS``), applied before
            ``config``, so that a user's config adds to a variant instead of replacing it.
        camera_models: the robot's calibrated camera models by id, to use instead of the cached
            self-calibration (``coopmcl_env.calibration_runs``); they must implement
            :class:`filters.mcl.camera_interface.CameraModel`. Not part of the spec (not JSON).
        share_world_with: an env of the same config built before, whose world's cameras (their
            static scenes, read-only) this env's world uses instead of building its own: the
            envs of a vector env. Not part of the spec.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        config: Mapping[str, Any] | None = None,
        render_mode: str | None = None,
        camera_models: Mapping[str, CameraModel] | None = None,
        variant: Mapping[str, Any] | None = None,
        *,
        share_world_with: CoopMCLEnv | None = None,
    ) -> None:
        super().__init__()
        self._share_world_with = share_world_with
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.config = self.configure(config, variant)
        self._given_camera_models = None if camera_models is None else dict(camera_models)
        self._own_filter_rng: np.random.Generator | None = None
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
            "range_sensor.range_m",
        ):
            require_positive(cfg, key)
        for key in (
            "action_repeat",
            "particles",
            "laser_beams",
            "n_cameras",
            "observation.headings",
            "observation.laser_beams",
            "cameras.max_cameras",
        ):
            require_positive(cfg, key, integer=True)
        cls._check_range_sensor(cfg)
        raster = cfg["observation"]["raster_size"]
        if not MIN_RASTER_SIZE <= raster <= MAX_RASTER_SIZE:
            raise ValueError(
                f"config key 'observation.raster_size' must be in [{MIN_RASTER_SIZE}, {MAX_RASTER_SIZE}], got {raster}"
            )
        cls._check_clock(cfg)
        if cfg["particles"] > MAX_PARTICLES:
            raise ValueError(f"config key 'particles' must be <= {MAX_PARTICLES:,}, got {cfg['particles']:,}")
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
        filter_seed = cfg["filter_seed"]
        if filter_seed is not None and (isinstance(filter_seed, bool) or filter_seed < 0):
            raise ValueError(f"config key 'filter_seed' must be None or an integer >= 0, got {filter_seed!r}")
        pose = cfg["start"]["pose"]
        if pose is not None and (len(pose) != 3 or not all(isinstance(v, numbers.Real) for v in pose)):
            raise ValueError(f"config key 'start.pose' must be None or [x, y, theta], got {pose!r}")
        for key, value in cfg["reward"].items():
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ValueError(f"config key 'reward.{key}' must be a number, got {value!r}")
        MCLConfig.from_dict({"n_particles": cfg["particles"], "laser_beams": cfg["laser_beams"], **cfg["filter"]})
        FaultConfig.from_dict(cfg["world"]["faults"])

    @staticmethod
    def _check_clock(cfg: Mapping[str, Any]) -> None:
        """A tick no longer than the motion model's step, an episode of a bounded number of ticks,
        and a step (``action_repeat`` ticks) no longer than the episode: otherwise one step or one
        episode runs for ever."""
        dt, limit, repeat = cfg["dt"], cfg["time_limit"], cfg["action_repeat"]
        if dt > MAX_DT_S:
            raise ValueError(f"config key 'dt' must be <= {MAX_DT_S} s, got {dt!r}")
        if limit / dt > MAX_EPISODE_TICKS:
            raise ValueError(
                f"config keys 'time_limit' / 'dt' = {limit!r} / {dt!r} give {limit / dt:.3g} ticks per episode; "
                f"at most {MAX_EPISODE_TICKS:,} are allowed"
            )
        if repeat * dt > limit + 1e-9:
            raise ValueError(
                f"config key 'action_repeat' = {repeat}: one step ({repeat} x dt = {repeat * dt:g} s) "
                f"would outlast the episode ('time_limit' = {limit!r} s)"
            )

    @staticmethod
    def _check_range_sensor(cfg: dict[str, Any]) -> None:
        """The range sensor's field of view and ray count, and the beams read from its scans:
        neither the filter nor the observation may ask for more beams than a scan has."""
        require_positive(cfg, "range_sensor.rays", integer=True, minimum=1)
        fov = cfg["range_sensor"]["fov_deg"]
        if not 0.0 < fov <= 360.0:
            raise ValueError(f"config key 'range_sensor.fov_deg' must be a number in (0, 360], got {fov!r}")
        rays = cfg["range_sensor"]["rays"]
        for key, beams in (("laser_beams", cfg["laser_beams"]), ("observation.laser_beams",
                                                               cfg["observation"].get("laser_beams"))):
            if beams is not None and beams > rays:
                raise ValueError(
                    f"config key {key!r} = {beams} exceeds the range sensor's rays: 'range_sensor.rays' = {rays}"
                )

    @staticmethod
    def laser_config(cfg: Mapping[str, Any]) -> LaserConfig:
        """The simulated range sensor of ``cfg["range_sensor"]``, with the laser's noise model."""
        sensor = cfg["range_sensor"]
        return LaserConfig(n_beams=sensor["rays"], fov=math.radians(sensor["fov_deg"]), max_range=sensor["range_m"])

    @classmethod
    def world_config(cls, cfg: Mapping[str, Any], robot: RobotConfig) -> WorldConfig:
        """The simulated world of ``cfg`` (its ``world``, ``cameras`` and ``range_sensor`` keys)."""
        cams = cfg["cameras"]
        return WorldConfig(
            dt=cfg["dt"],
            robot=robot,
            camera_mode=cams["mode"],
            people=cfg["world"]["people"],
            occluders=cfg["world"]["occluders"],
            cameras=None if cams["ids"] is None else tuple(cams["ids"]),
            lighting_sigma=cfg["world"]["lighting_sigma"],
            laser=cls.laser_config(cfg),
            faults=FaultConfig.from_dict(cfg["world"]["faults"]),
        )

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        c = self.config
        cams = c["cameras"]
        self.scenario, self._scenario_key = shared_scenario(c["map"], c["scenario"], c["scenario_seed"], c["n_cameras"])
        own_scenario = c["scenario"] is None and scenario_path_for_map(map_path(c["map"])).is_file()
        if own_scenario and c["n_cameras"] != len(self.scenario.cameras):
            raise ValueError(
                f"config key 'n_cameras' = {c['n_cameras']}: map {c['map']!r} ships its own scenario with "
                f"{len(self.scenario.cameras)} cameras ({scenario_path_for_map(map_path(c['map'])).name}); "
                "n_cameras applies to generated scenarios only"
            )
        robot = RobotConfig(dt=c["dt"])
        for name, value, limit in (
            ("action.linear_speed", c["action"]["linear_speed"], robot.max_linear_speed),
            ("action.angular_speed", c["action"]["angular_speed"], robot.max_angular_speed),
        ):
            if value > limit:
                raise ValueError(f"config key {name!r} = {value} exceeds the robot's limit {limit}")
        world_config = self.world_config(c, robot)
        other = self._share_world_with
        shared = None
        if other is not None and other.world.scenario is self.scenario and other.world.config == world_config:
            shared = other.world
        self.world = World(self.scenario, world_config, share_from=shared)
        self._share_world_with = None
        self.camera_ids: tuple[str, ...] = tuple(self.world.cameras)
        if len(self.camera_ids) > cams["max_cameras"]:
            raise ValueError(
                f"scenario {self.scenario.name!r} has {len(self.camera_ids)} cameras but cameras.max_cameras is "
                f"{cams['max_cameras']}: raise it or choose cameras with cameras.ids"
            )
        models = self._robot_camera_models()
        mcl_config = MCLConfig.from_dict(
            {"n_particles": c["particles"], "laser_beams": c["laser_beams"], **c["filter"]}
        )
        expected = None
        if laser_model_class(mcl_config.laser_model).backend is LaserBackend.RANGE_TABLE:
            expected = SharedRangeTable(
                self.scenario.grid, world_config.laser.max_range, mcl_config.range_table_headings
            )
        self.filter = CoopMCL(self.scenario.grid, mcl_config, cameras=models, expected_ranges=expected)
        switches = EvidenceSwitches(cams["positive"], cams["negative"], cams["occlusion"])
        self.robot = RobotRuntime(self.filter, self.camera_ids, self._build_perception(models), switches, listener=self)
        self.action_type = make_action(c["action"], robot)
        self.action_space = self.action_type.space()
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
        context = ObservationContext(
            grid=self.scenario.grid,
            scenario_key=self._scenario_key,
            cameras=dict(self.robot.cameras),  # a snapshot: the defence may swap a model later
            camera_ids=self.camera_ids,
            max_cameras=cams["max_cameras"],
            task_size=self.task_vector_size(),
            time_limit=c["time_limit"],
            linear_speed=c["action"]["linear_speed"],
            angular_speed=c["action"]["angular_speed"],
            entropy_min=self.entropy_min,
            entropy_max=self.entropy_max,
        )
        self.observation_type = make_observation(context, c["observation"])
        self.observation_space = self.observation_type.space()
        self._observation_context = context
        self._observed_cameras = self.robot.cameras
        self._built_for = self._camera_models_key()
        self._original_observation = (self._built_for, self.observation_type)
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

    @property
    def robot_cameras(self) -> Mapping[str, CameraModel]:
        """The robot's calibrated camera models, by id (those its filter uses)."""
        return self.robot.cameras

    @property
    def last_scan(self) -> LaserScan | None:
        """The latest laser scan the robot received."""
        return self.robot.last_scan

    def _build_perception(self, models: Mapping[str, CameraModel]) -> dict[str, CameraPerception]:
        """Image mode: the robot's perception pipeline of each camera whose frames it uses."""
        if self.config["cameras"]["mode"] != "image":
            return {}
        return {cid: shared_perception(self.world, self._scenario_key, cid) for cid in self._perception_cameras(models)}

    def _perception_cameras(self, models: Mapping[str, CameraModel]) -> tuple[str, ...]:
        """The cameras whose frames the robot processes: those it has a calibrated model of."""
        return tuple(models)

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        # OpenCV background models do not pickle; the perception is rebuilt from the process cache
        state["robot"] = copy.copy(self.robot)
        state["robot"].perception = {}
        state["_renderer"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.robot.perception = self._build_perception(self.robot.cameras)

    # ------------------------------------------------------------------ episode state
    def _clear_episode(self) -> None:
        self.robot.clear()
        self.time = 0.0
        self.steps = 0
        self.collisions = 0
        self.collided = False
        self.last_command = (0.0, 0.0)
        self.last_action: Any = None
        self.entropy = self.entropy_max
        self.estimate_mean = np.zeros(3)
        self._pose_errors: tuple[float, float] | None = None
        self.estimate_cov = np.eye(3)
        self.ess = 0.0
        self.weights = np.zeros(0)
        self.last_reward_terms: dict[str, float] = {}
        self.travelled = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self._seed_filter_stream(seed)
        options = {} if options is None else dict(options)
        unknown = set(options) - {"pose"}
        if unknown:
            raise ValueError(f"reset options: unknown key(s) {sorted(unknown)}; known: ['pose']")
        self._clear_episode()
        pose = options.get("pose", self.config["start"]["pose"])
        messages = self.world.reset(self.np_random, None if pose is None else np.asarray(pose, dtype=np.float64))
        self._reset_task(options)
        self.robot.receive(messages)
        self._refresh_belief()
        self._after_reset()
        obs = self.observation_type.observe(self.belief_snapshot())
        info = self._info()
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        for v, w in self.begin_step(action):
            result = self.world.step(v, w)
            self.note_tick(result)
            self.robot.receive(result.messages)
            self.last_command = (v, w)
        return self.end_step()

    # The parts of step(), for a caller that steps many envs tick by tick together
    # (coopmcl_env.envs.batched): begin_step, then per tick the world's step, note_tick, the
    # robot's receive and last_command, then end_step.
    def begin_step(self, action: Any) -> Iterator[tuple[float, float]]:
        """Start a step: the (v, ω) of each of its ticks (checked now, driving nothing yet)."""
        ticks = self.action_type.ticks(action, self.robot, self.config["action_repeat"], self._episode_ends_now)
        self.last_action = action
        self._entropy_before = self.entropy
        self.collided = False
        self.robot.new_step()
        self._travelled_in_step = 0.0
        return ticks

    def note_tick(self, result: WorldStep) -> None:
        """Count one tick's motion of the step: whether it collided, how far it went."""
        self.collided |= bool(result.collided)
        self._travelled_in_step += result.travelled

    def end_step(
        self, belief: BeliefSummary | None = None, *, observe: bool = True
    ) -> tuple[Any, float, bool, bool, dict]:
        """End the step after its ticks: the belief read-out (``belief``: its summary, computed
        already), reward, flags, observation and info. ``observe=False`` leaves the observation
        (None) to the caller, who encodes :meth:`belief_snapshot` itself (many envs' at once)."""
        self.time = self.world.time
        self.steps += 1
        self.collisions += int(self.collided)
        self.travelled = self._travelled_in_step
        self._refresh_belief(belief)
        terminated = self._is_terminated()
        truncated = (not terminated) and self._is_truncated()
        terms = self._reward_terms(self._entropy_before, terminated)
        self.last_reward_terms = terms
        reward = float(sum(terms.values()))
        obs = self.observation_type.observe(self.belief_snapshot()) if observe else None
        info = self._info()
        info.update(self.action_type.step_info())
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, truncated, info

    def _seed_filter_stream(self, seed: int | None) -> None:
        """Give the filter its own Generator when ``filter_seed`` is set, seeded by the episode's
        seed and ``filter_seed`` (a reset without a seed continues it, as ``np_random`` does)."""
        offset = self.config["filter_seed"]
        if offset is None:
            self._own_filter_rng = None
        elif seed is not None or self._own_filter_rng is None:
            entropy = None if seed is None else [int(seed), int(offset)]
            self._own_filter_rng = np.random.default_rng(np.random.SeedSequence(entropy))

    @property
    def filter_rng(self) -> np.random.Generator:
        """The Generator the filter draws from: the env's ``np_random`` (one stream with the
        world) unless ``filter_seed`` gives the filter a stream of its own."""
        return self.np_random if self._own_filter_rng is None else self._own_filter_rng

    def _episode_ends_now(self) -> bool:
        """Whether the episode would end if the step ended at this tick: what an action that
        spans many ticks (a goal) asks between them, so that its step ends where the episode
        does. It brings the clock and the belief summary up to the tick, as the step's end does."""
        self.time = self.world.time
        self._refresh_belief()
        return self._is_terminated() or self._is_truncated()

    def _refresh_belief(self, summary: BeliefSummary | None = None) -> None:
        """Estimate, covariance, entropy and N_eff once per step, from one weight vector (the
        filter's estimators fused into one compiled pass: :func:`filters.mcl.estimates.belief_summary`;
        ``summary``: that pass's result for the filter's weights now, made already)."""
        f = self.filter
        w = f.weights
        self.weights = w
        if summary is None:
            summary = belief_summary(f.poses, w, f.config.entropy_bin_xy, f.config.entropy_bin_theta)
        self.estimate_mean, self.estimate_cov = summary.mean, summary.cov
        self._pose_errors = None
        self.entropy, self.ess = summary.entropy, summary.ess
        # The runtime takes a new mapping only when the defence swapped a model (or a new run
        # brought the first ones back): an identity test per step, the models compared then.
        if self.robot.cameras is not self._observed_cameras:
            self._observe_current_models()

    def _camera_models_key(self) -> tuple[tuple[str, int], ...]:
        """Which camera models the robot uses now (the defence swaps a re-calibrated one in)."""
        return tuple((cid, id(model)) for cid, model in self.robot.cameras.items())

    def _observe_current_models(self) -> None:
        """The observation type for the robot's current camera models, so that the camera-view
        slots and channels show the views the robot now believes in; the episode's first models
        (a new episode brings them back) keep the type built with the env. The spaces are the same."""
        self._observed_cameras = self.robot.cameras
        key = self._camera_models_key()
        if key == self._built_for:
            return
        original_key, original = self._original_observation
        if key == original_key:
            self.observation_type = original
        else:
            context = dataclasses.replace(self._observation_context, cameras=dict(self.robot.cameras))
            self.observation_type = make_observation(context, self.config["observation"])
        self._built_for = key

    def belief_snapshot(self) -> BeliefSnapshot:
        """The belief and the robot's reports now: all that the observation encodes."""
        robot = self.robot
        return BeliefSnapshot(
            poses=self.filter.poses,
            weights=self.weights,
            mean=self.estimate_mean,
            cov=self.estimate_cov,
            entropy=self.entropy,
            ess=self.ess,
            n_particles=self.filter.n_particles,
            time=self.time,
            collided=self.collided,
            command=self.last_command,
            scan=robot.last_scan,
            frame_now=robot.frame_now,
            detected=robot.detected,
            last_positive=robot.last_positive,
            task=self.task_vector(),
            view=self.view_channel(self.config["observation"]["raster_size"]),
        )

    # ------------------------------------------------------------------ the robot's side
    def robot_state(self) -> RobotState:
        """The robot's own state and models (:class:`RobotState`) — the one accessor through which
        scripted policies may look past the Gym observation. It exposes the belief, the map, the
        calibrated cameras and the latest sensor reports, never the world's truth."""
        f = self.filter
        robot = self.robot
        detections: dict[str, NDArray[np.float64] | None] = {}
        for k, cid in enumerate(self.camera_ids):
            if cid in robot.last_pixel or robot.frame_now[k] or robot.detected[k]:
                pixel = robot.last_pixel.get(cid) if robot.detected[k] else None
                detections[cid] = None if pixel is None else readonly_copy(pixel)
        action = self.action_type
        commands = tuple(action.commands) if hasattr(action, "commands") else None
        speeds = (float(self.config["action"]["linear_speed"]), float(self.config["action"]["angular_speed"]))
        scenario = self.scenario
        return RobotState(
            time=float(self.time),
            particles=readonly_copy(f.poses),
            weights=readonly_copy(self.weights if self.weights.size == f.n_particles else f.weights),
            grid=scenario.grid,
            cameras=dict(robot.cameras),
            camera_ids=tuple(self.camera_ids),
            filter_config=f.config,
            scan=self.last_scan,
            frames_now=frozenset(cid for k, cid in enumerate(self.camera_ids) if robot.frame_now[k]),
            detections=detections,
            commands=commands,
            command_scale=speeds,
            step_s=float(self.config["dt"] * self.config["action_repeat"]),
            robot_radius=float(self.world.config.robot.radius),
            places={name: tuple(float(v) for v in pose) for name, pose in scenario.places.items()},
            paths={name: readonly_copy(scenario.path_points(name)) for name in scenario.paths},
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
        self._fault_info(info)
        info.update(self._task_info())
        return info

    def _fault_info(self, info: dict[str, Any]) -> None:
        """``info["fault"]``: the fault the episode drew (``world.faults.draw_one_per_episode``);
        ``info["refused_detections"]``: the robot's refused camera reports by camera id, whenever
        the world has faults or the robot refused one (absent otherwise, as before faults);
        ``info["refused_scans"]``: the scans the robot refused for carrying no range information,
        once it has refused one (absent before, as in a run whose laser never blacked out); with
        ``filter.camera_defence``, ``info["quarantined_cameras"]`` (sorted ids),
        ``info["gated_detections"]`` and ``info["recalibrated_cameras"]`` (counts by camera id)."""
        faults = self.world.faults
        refused = self.robot.refused_detections
        if faults is not None and faults.drawn is not None:
            info["fault"] = fault_info(*faults.drawn)
        if faults is not None or refused:
            info["refused_detections"] = dict(refused)
        if self.robot.refused_scans:
            info["refused_scans"] = self.robot.refused_scans
        if self.robot.health is not None:
            info.update(self.robot.health.summary())

    # ------------------------------------------------------------------ hooks
    def _reset_task(self, options: dict[str, Any]) -> None:
        """Initialise the belief for the task (default: global localization)."""
        self.filter.reset_global(self.filter_rng)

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
