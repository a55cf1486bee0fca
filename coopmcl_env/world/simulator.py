"""The simulated world: one scenario's map, robot, odometry, laser, people and cameras, advanced
in fixed ticks, producing the stamped sensor messages a real robot would receive.

Data flow of one tick ``[t, t + dt)`` (``docs/design.md``):

1. the robot executes the command ``(v, ω)`` for ``dt`` against the true map and the people
   (collision-checked), the people walk;
2. odometry reports the (noisy) increment since the last tick, stamped ``t + dt``;
3. the laser scans when it is due (its own rate), stamped with the time it is taken;
4. each camera takes the frames that fall due in the tick — rendered images (``"image"`` mode)
   or, in the fast ``"geometric"`` mode, the detection its detector would report, reproduced
   analytically with the detector's measured pixel noise, detection probability and false
   detections — and queues them for delivery ``latency_s`` later;
5. the frames whose arrival time has come are handed out, still stamped with their capture time.

Everything the world knows but the robot must not — the true pose, the true camera parameters,
where people really stand — is kept here and offered only through the ``truth`` accessors, for
scoring and rendering.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coopmcl_env.world.camera import CameraSpec, SimCamera, people_geometry_checked
from coopmcl_env.world.faults import CameraMoved, EpisodeFaults, FaultConfig
from coopmcl_env.world.laser import LaserConfig, LaserSimulator
from coopmcl_env.world.odometry import OdometryConfig, OdometrySimulator
from coopmcl_env.world.people import People
from coopmcl_env.world.robot import DiffDriveRobot, RobotConfig
from coopmcl_env.world.scenario import Scenario
from filters.messages import CameraDetection, CameraFrame, LaserScan, OdometryIncrement

CAMERA_MODES = ("image", "geometric")
Message = OdometryIncrement | LaserScan | CameraFrame | CameraDetection
_EPS = 1e-9
#: Moved cameras a world keeps built (a few episodes' worth of the Faulty variant's moves).
_MOVED_CAMERAS_KEPT = 4
PeopleState = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.uint8]]
"""(positions (P, 2), radii (P,), heights (P,), colours BGR (P, 3)) of the people at one instant."""


def _readonly_empty(shape: tuple[int, ...], dtype: type = np.float64) -> NDArray:
    a = np.zeros(shape, dtype=dtype)
    a.flags.writeable = False
    return a


_NO_PEOPLE_XY = _readonly_empty((0, 2))
_NO_PEOPLE_R = _readonly_empty((0,))
_NO_PEOPLE_BGR = _readonly_empty((0, 3), np.uint8)


@dataclass(frozen=True)
class GeometricDetectorModel:
    """The marker detector's behaviour, reproduced without images (``camera_mode="geometric"``):
    a marker truly in view is reported with probability ``detection_probability`` at its true
    pixel plus isotropic Gaussian noise of ``pixel_sigma`` px; a frame without the robot reports a
    false detection at a uniformly random pixel with probability ``false_detection_rate``. Fit
    these figures to the image pipeline's measured ones (``coopmcl bench`` reports them)."""

    pixel_sigma: float = 0.5
    detection_probability: float = 0.98
    false_detection_rate: float = 0.002
    min_marker_pixels: int = 6

    def __post_init__(self) -> None:
        if not (math.isfinite(self.pixel_sigma) and self.pixel_sigma >= 0):
            raise ValueError(f"geometric.pixel_sigma must be >= 0, got {self.pixel_sigma!r}")
        for name in ("detection_probability", "false_detection_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"geometric.{name} must be a probability in [0, 1], got {value!r}")
        if int(self.min_marker_pixels) != self.min_marker_pixels or self.min_marker_pixels < 1:
            raise ValueError(f"geometric.min_marker_pixels must be an integer >= 1, got {self.min_marker_pixels!r}")


@dataclass(frozen=True)
class WorldConfig:
    """Everything about the simulated world that is not in the scenario.

    ``people`` enables the scenario's walkers, ``occluders`` its standing people (the paper's
    experiment 4.3), ``cameras`` selects cameras by id (``None``: all of the scenario's, ``()``:
    none). ``lighting_sigma`` is the stationary standard deviation of each camera's global gain
    (an Ornstein–Uhlenbeck process with time constant ``lighting_tau_s``): clouds and lamps.
    ``faults``: the camera network's and the laser's faults (:mod:`coopmcl_env.world.faults`;
    default none).
    """

    dt: float = 0.1
    robot: RobotConfig = field(default_factory=RobotConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    laser: LaserConfig = field(default_factory=LaserConfig)
    camera_mode: str = "image"
    geometric: GeometricDetectorModel = field(default_factory=GeometricDetectorModel)
    people: bool = True
    occluders: bool = False
    cameras: tuple[str, ...] | None = None
    lighting_sigma: float = 0.08
    lighting_tau_s: float = 20.0
    texture_seed: int = 0
    faults: FaultConfig = field(default_factory=FaultConfig)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"world.dt must be > 0 seconds, got {self.dt!r}")
        if abs(self.dt - self.robot.dt) > 1e-12:
            raise ValueError(f"world.dt ({self.dt}) and robot.dt ({self.robot.dt}) must agree")
        if self.camera_mode not in CAMERA_MODES:
            raise ValueError(f"world.camera_mode must be one of {CAMERA_MODES}, got {self.camera_mode!r}")
        if not (math.isfinite(self.lighting_sigma) and 0.0 <= self.lighting_sigma < 0.5):
            raise ValueError(f"world.lighting_sigma must lie in [0, 0.5), got {self.lighting_sigma!r}")
        if not (math.isfinite(self.lighting_tau_s) and self.lighting_tau_s > 0):
            raise ValueError(f"world.lighting_tau_s must be > 0, got {self.lighting_tau_s!r}")
        if self.cameras is not None and (
            isinstance(self.cameras, str) or not all(isinstance(c, str) for c in self.cameras)
        ):
            raise ValueError(f"world.cameras must be None or a tuple of camera ids, got {self.cameras!r}")
        if not isinstance(self.faults, FaultConfig):
            raise ValueError(f"world.faults must be a FaultConfig, got {type(self.faults).__name__}")


#: The simulated cameras built in this process, by scenario (its id, checked against a weak
#: reference to it) and then by spec and texture seed.
_CAMERAS: dict[int, tuple[weakref.ref, dict[tuple[CameraSpec, int], SimCamera]]] = {}
_CAMERAS_LOCK = threading.Lock()


def _shared_camera(scenario: Scenario, spec: CameraSpec, texture_seed: int) -> SimCamera:
    """The simulated camera of ``spec`` over ``scenario``'s map, built once per process: its static
    scene is read-only once built and rendering it takes seconds, so every world of the scenario
    (every env of a process, every episode of a demonstration job) uses the one."""
    with _CAMERAS_LOCK:
        entry = _CAMERAS.get(id(scenario))
        if entry is None or entry[0]() is not scenario:
            entry = (weakref.ref(scenario), {})
            _CAMERAS[id(scenario)] = entry
        cameras = entry[1]
        camera = cameras.get((spec, texture_seed))
        if camera is None:
            camera = cameras[(spec, texture_seed)] = SimCamera(spec, scenario.grid, texture_seed=texture_seed)
        return camera


@dataclass(frozen=True)
class WorldStep:
    """What one tick produced: the messages delivered to the robot in it, and whether the
    commanded motion was cut short by a collision."""

    time: float
    messages: tuple[Message, ...]
    collided: bool
    travelled: float


@dataclass(frozen=True)
class TickInProgress:
    """A tick between :meth:`World.begin_tick` and :meth:`World.finish_tick`: its interval
    ``[t0, t1)``, the messages so far (the odometry's), the people as they stand now, and the
    robot's motion (collided, metres travelled)."""

    t0: float
    t1: float
    messages: list[Message]
    people: PeopleState
    collided: bool
    travelled: float


class World:
    """A scenario brought to life. Build once (cameras precompute their static scene), then
    ``reset(rng)`` per episode and ``step(v, w)`` per tick."""

    def __init__(self, scenario: Scenario, config: WorldConfig | None = None, share_from: World | None = None) -> None:
        """``share_from``: a world of the same scenario and config whose cameras (their static
        scenes, read-only once built) this one uses instead of building its own — the worlds of
        a vector env, stepped in one thread."""
        self.scenario = scenario
        self.config = config if config is not None else WorldConfig()
        self.grid = scenario.grid
        self.robot = DiffDriveRobot(self.grid, self.config.robot)
        self.odometry = OdometrySimulator(self.config.odometry)
        self.laser = LaserSimulator(self.grid, self.config.laser)
        known = [c.id for c in scenario.cameras]
        wanted = known if self.config.cameras is None else list(self.config.cameras)
        unknown = sorted(set(wanted) - set(known))
        if unknown:
            raise ValueError(f"world.cameras names {unknown}, which scenario {scenario.name!r} lacks (it has {known})")
        if share_from is not None and (share_from.scenario is not scenario or share_from.config != self.config):
            raise ValueError("World(share_from=...): that world has another scenario or config")
        self._texture_seeds = {spec.id: self.config.texture_seed + i for i, spec in enumerate(scenario.cameras)}
        self.cameras: dict[str, SimCamera] = (
            dict(share_from.cameras)
            if share_from is not None
            else {
                spec.id: _shared_camera(scenario, spec, self._texture_seeds[spec.id])
                for spec in scenario.cameras
                if spec.id in wanted
            }
        )
        for kind, fault in self.config.faults.listed():
            if fault.camera not in (None, "random", *self.cameras):
                raise ValueError(
                    f"world.faults.{kind}.camera is {fault.camera!r}, "
                    f"not one of the world's cameras {sorted(self.cameras)}"
                )
        specs = list(scenario.people) if self.config.people else []
        if self.config.occluders:
            specs += [o.as_person() for o in scenario.occluders]
        self.people = People(specs, self.grid) if specs else None
        self._rng: np.random.Generator | None = None
        self._pose = np.zeros(3)
        self._time = 0.0
        self._tick = 0
        self._next_laser = 0.0
        self._lighting = {cid: 1.0 for cid in self.cameras}
        self._queue: list[tuple[float, int, Message]] = []
        self._sequence = 0
        self._faults: EpisodeFaults | None = None
        self._moved_cameras: dict[tuple[str, CameraMoved], SimCamera] = {}

    # ------------------------------------------------------------------ episode
    def reset(self, rng: np.random.Generator, robot_pose: ArrayLike | None = None) -> tuple[Message, ...]:
        """Start an episode at ``robot_pose`` (default: a random free pose drawn from ``rng``).
        Returns the messages available at time 0 (a first laser scan)."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self._rng = rng
        self._time = 0.0
        self._tick = 0
        self._queue.clear()
        self._sequence = 0
        self._lighting = {cid: 1.0 for cid in self.cameras}
        # Faults draw from a generator of their own, spawned only when there are faults: the
        # episode's stream is then the same as without them (spawning draws nothing from it).
        faults = self.config.faults
        self._faults = EpisodeFaults(faults, tuple(self.cameras), rng) if faults.active else None
        if self.people is not None:
            self.people.reset(rng)
        if robot_pose is None:
            pose = self._random_free_pose(rng)
        else:
            pose = np.asarray(robot_pose, dtype=np.float64).reshape(-1)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                raise ValueError(f"robot_pose must be three finite numbers (x, y, theta), got {robot_pose!r}")
            if not self.robot.is_free(pose, *self._people_obstacles()):
                raise ValueError(f"robot_pose {pose.tolist()} overlaps a wall, the map's edge or a person")
        self._pose = pose.copy()
        # The odometry frame starts wherever the wheel encoders were zeroed, not at the truth.
        self.odometry.reset(np.zeros(3), 0.0)
        self._next_laser = 0.0
        messages: list[Message] = []
        self._scan_if_due(messages)
        self._capture_cameras(-_EPS, _EPS, messages)
        self._deliver(messages)
        return tuple(messages)

    def step(self, v: float, w: float) -> WorldStep:
        """Advance one tick under the command ``(v, ω)``."""
        return self.finish_tick(self.begin_tick(v, w))

    def begin_tick(self, v: float, w: float) -> TickInProgress:
        """The first part of :meth:`step`: the robot drives, the people walk, the odometry
        reports. :meth:`finish_tick` takes the sensors' part from there; between the two, a
        caller stepping many worlds may ray-cast all their lasers at once (:meth:`laser_due`,
        :func:`coopmcl_env.world.laser.true_ranges_batch`)."""
        if self._rng is None:
            raise RuntimeError("World.step() called before reset()")
        rng = self._rng
        dt = self.config.dt
        v, w = float(v), float(w)
        self.robot.config.check_command(v, w)
        # Below, the parts get arguments the world has checked already (its own pose, the
        # crowd's own arrays, its clock): their public methods' checks cost more than their work.
        before = self._pose
        x, y, theta = before.tolist()
        result = self.robot.step_checked(x, y, theta, v, w, *self._people_obstacles())
        self._pose = result.pose
        self._tick += 1
        # Time from the tick count, so that it does not drift by rounding over long episodes.
        t0, t1 = self._time, self._tick * dt
        if self.people is not None:
            nx, ny, _ = self._pose.tolist()
            self.people.step_checked(dt, rng, nx, ny, self.config.robot.radius)
        self._time = t1
        messages: list[Message] = [self.odometry.update_checked(before, self._pose, t1, rng)]
        return TickInProgress(t0, t1, messages, self.people_state(), result.collided, result.travelled)

    def laser_due(self) -> bool:
        """Whether the laser scans at this tick (between :meth:`begin_tick` and :meth:`finish_tick`)."""
        return not self._time + _EPS < self._next_laser

    def finish_tick(self, tick: TickInProgress, true_ranges: NDArray[np.float64] | None = None) -> WorldStep:
        """The rest of :meth:`step` after :meth:`begin_tick`: the laser scans when it is due (from
        ``true_ranges``, the noise-free ranges of this tick's pose, when the caller has them),
        the cameras take their frames, the messages due are delivered."""
        messages = tick.messages
        self._scan_if_due(messages, tick.people, true_ranges)
        self._capture_cameras(tick.t0 + _EPS, tick.t1 + _EPS, messages, tick.people)
        self._deliver(messages)
        return WorldStep(tick.t1, tuple(messages), tick.collided, tick.travelled)

    # ------------------------------------------------------------------ truth (scoring only)
    @property
    def time(self) -> float:
        return self._time

    @property
    def true_pose(self) -> NDArray[np.float64]:
        """The robot's true pose — for scoring and rendering, never for the estimator."""
        return self._pose.copy()

    @property
    def odometry_pose(self) -> NDArray[np.float64]:
        """The pose the robot's dead reckoning believes, in its odometry frame."""
        return self.odometry.pose.copy()

    def people_state(self) -> PeopleState:
        """(positions (P, 2), radii, heights, colours BGR) of everyone in the world now."""
        if self.people is None:
            return _NO_PEOPLE_XY, _NO_PEOPLE_R, _NO_PEOPLE_R, _NO_PEOPLE_BGR
        p = self.people
        return p.positions, p.radii, p.heights, p.colours

    @property
    def faults(self) -> EpisodeFaults | None:
        """This episode's faults, their cameras resolved (None without faults) — the truth, for
        scoring and reporting only."""
        return self._faults

    def marker_in_view(self, camera_id: str) -> bool:
        xy, radii, heights, _ = self.people_state()
        return self.cameras[camera_id].marker_in_view(self._pose, xy, radii, heights)

    def empty_scene_frames(
        self, camera_id: str, n: int, rng: np.random.Generator | None = None
    ) -> list[NDArray[np.uint8]]:
        """``n`` frames of a camera's empty scene (no robot, no people) under lighting drawn from
        the world's lighting model: what a camera system records while the building is empty,
        for the robot's background model to learn from. Draws from ``rng``, by default the
        episode's generator."""
        if rng is None:
            if self._rng is None:
                raise RuntimeError("World.empty_scene_frames() called before reset() without an rng")
            rng = self._rng
        if camera_id not in self.cameras:
            raise ValueError(f"unknown camera {camera_id!r}; the world has {sorted(self.cameras)}")
        camera = self.cameras[camera_id]
        gains = 1.0 + self.config.lighting_sigma * rng.standard_normal(n)
        return [camera.render(None, None, stamp=self._time, rng=rng, lighting=float(g)) for g in gains]

    # ------------------------------------------------------------------ internals
    def _people_obstacles(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(positions (P, 2), radii (P,)) of the people now — float64 and C-contiguous, as the
        parts' checked paths take them (empty without people)."""
        if self.people is None:
            return _NO_PEOPLE_XY, _NO_PEOPLE_R
        return self.people.positions, self.people.radii

    def _random_free_pose(self, rng: np.random.Generator) -> NDArray[np.float64]:
        clearance = self.config.robot.radius + self.grid.resolution
        for _ in range(1000):
            pose = self.grid.sample_free_poses(rng, 1, clearance=clearance)[0]
            if self.robot.is_free(pose, *self._people_obstacles()):
                return pose
        raise RuntimeError(f"no free pose for the robot found on map {self.grid.name!r}")

    def _scan_if_due(
        self,
        messages: list[Message],
        people_now: PeopleState | None = None,
        true_ranges: NDArray[np.float64] | None = None,
    ) -> None:
        if self._time + _EPS < self._next_laser:
            return
        if true_ranges is None:
            xy, radii, _, _ = self.people_state() if people_now is None else people_now
            x, y, theta = self._pose.tolist()
            scan = self.laser.scan_checked(x, y, theta, self._time, self._rng, xy, radii)
        else:
            scan = self.laser.scan_from_truth(true_ranges, self._time, self._rng)
        messages.append(scan if self._faults is None else self._faults.on_scan(scan))
        period = 1.0 / self.config.laser.rate_hz
        # Scans fall on the tick grid: a laser slower than the tick skips ticks.
        self._next_laser = self._next_laser + period * max(1, math.floor((self._time - self._next_laser) / period + 1))

    def _capture_cameras(
        self, t0: float, t1: float, messages: Sequence[Message], people_now: PeopleState | None = None
    ) -> None:
        """Take the frames falling due in ``[t0, t1)``; they show the world as it is at this
        tick (``people_now``: its :meth:`people_state`, if at hand) and carry its time as their
        stamp."""
        rng = self._rng
        faults = self._faults
        xy, radii, heights, colours = self.people_state() if people_now is None else people_now
        people = None  # the (N, 4) geometry of the geometric mode, built on the first frame
        for cid, camera in self.cameras.items():
            if camera.spec.frame_count(t0, t1) == 0:
                continue
            stamp = self._time
            self._advance_lighting(cid)
            arrival = camera.spec.arrival_time(stamp)
            if faults is not None:
                moved = faults.camera_pose_moved(cid, stamp)
                if moved is not None:
                    camera = self._moved_camera(camera, moved)
            if self.config.camera_mode == "image":
                message: Message = camera.capture(
                    stamp, self._pose, xy, radii, heights, colours, rng, lighting=self._lighting[cid]
                )
            else:
                if people is None:
                    people = people_geometry_checked(xy, radii, heights)
                message = self._geometric_detection(camera, stamp, arrival, people)
            if faults is not None:
                delivered = faults.on_frame(message, arrival, (camera.width, camera.height))
                if delivered is None:
                    continue
                message, arrival = delivered
            self._sequence += 1
            heapq.heappush(self._queue, (arrival, self._sequence, message))

    def _moved_camera(self, camera: SimCamera, moved: CameraMoved) -> SimCamera:
        """The simulated camera as it hangs after ``moved``: its mount shifted and turned, the
        same texture (it is the same room), built once per move."""
        key = (camera.spec.id, moved)
        built = self._moved_cameras.get(key)
        if built is None:
            spec = camera.spec
            x, y, z = spec.position
            dx, dy = moved.offset_m
            moved_spec = dataclasses.replace(
                spec, position=(x + dx, y + dy, z), yaw=spec.yaw + math.radians(moved.rotation_deg)
            )
            built = SimCamera(moved_spec, self.grid, texture_seed=self._texture_seeds[spec.id])
            if len(self._moved_cameras) >= _MOVED_CAMERAS_KEPT:
                self._moved_cameras.pop(next(iter(self._moved_cameras)))
            self._moved_cameras[key] = built
        return built

    def _geometric_detection(
        self,
        camera: SimCamera,
        stamp: float,
        arrival: float,
        people: NDArray[np.float64],
    ) -> CameraDetection:
        """The detector's report reproduced from the truth: ``marker_in_view`` (with
        ``min_marker_pixels``) and the people mask (``foreground_mask``) come from the bodies'
        bounding boxes (:meth:`SimCamera.geometric_truth`), no label image; the mask is deferred
        until a reader asks for it (:meth:`CameraDetection.foreground_mask`)."""
        model = self.config.geometric
        rng = self._rng
        true_pixel, foreground = camera.geometric_truth(
            self._pose, people, model.min_marker_pixels, defer_foreground=True
        )
        in_view = true_pixel is not None
        pixel = None
        confidence = 0.0
        draw = rng.random(3)
        if in_view and draw[0] < model.detection_probability:
            pixel = true_pixel + model.pixel_sigma * rng.standard_normal(2)
            confidence = 1.0
        elif not in_view and draw[1] < model.false_detection_rate:
            pixel = np.array([draw[2] * camera.width, rng.random() * camera.height]) - 0.5
            confidence = 0.3
        return CameraDetection(camera.spec.id, stamp, arrival, pixel, confidence, foreground)

    def _advance_lighting(self, camera_id: str) -> None:
        sigma = self.config.lighting_sigma
        if sigma == 0:
            return
        period = 1.0 / self.cameras[camera_id].spec.rate_hz
        rho = math.exp(-period / self.config.lighting_tau_s)
        deviation = self._lighting[camera_id] - 1.0
        innovation = sigma * math.sqrt(1 - rho * rho) * self._rng.standard_normal()
        self._lighting[camera_id] = 1.0 + rho * deviation + innovation

    def _deliver(self, messages: list[Message]) -> None:
        while self._queue and self._queue[0][0] <= self._time + _EPS:
            messages.append(heapq.heappop(self._queue)[2])

