"""Environmental cameras, the truth side: mounted Tsai cameras that render real images.

A :class:`SimCamera` holds a camera's *true* parameters (a :class:`~filters.camera_model.TsaiCamera`)
and renders what it sees: a textured floor, walls extruded from the map's blocked cells, people as
upright bodies and the robot with its coloured marker on top, under changing light and with
sensor noise (OpenCV BGR uint8). Only the simulator and the scoring code may touch the truth it
holds (:attr:`SimCamera.true_camera`, :meth:`SimCamera.marker_pixel`,
:meth:`SimCamera.marker_in_view`, :attr:`SimCamera.visible_floor_region`,
:meth:`SimCamera.foreground_mask`, :meth:`SimCamera.occluded_floor_region`); the robot receives
only :class:`~filters.messages.CameraFrame` images with their timestamps.

Timing: a camera captures at ``phase_s + k / rate_hz``; a frame reaches the robot
``latency_s`` later (:meth:`CameraSpec.frame_times`, :meth:`CameraSpec.capture_schedule`).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from coopmcl_env.world import appearance as look
from coopmcl_env.world import render_camera as kernels
from coopmcl_env.world.visibility import visible_floor_mask
from filters.camera_model import TsaiCamera, TsaiIntrinsics
from filters.geometry import all_finite
from filters.maps import OccupancyGrid
from filters.messages import CameraFrame

DEFAULT_INTRINSICS = TsaiIntrinsics(f=3.0, kappa1=5e-3, cx=162.3, cy=118.7, sx=1.0)
"""320×240, 300 px focal length, a slightly off-centre principal point and a few pixels of barrel
distortion in the corners: enough that a calibration which ignores any of them is visibly wrong."""

_TEXTURE_TABLE = 64
_NOISE_TEXTURE = 256
_NOISE_SEQUENCE = 1 << 18


@dataclass(frozen=True)
class CameraSpec:
    """A wall-mounted camera: where it hangs, where it looks, its intrinsics and its timing.

    ``yaw`` is the heading of the optical axis in the map frame, ``pitch`` the tilt below the
    horizontal, ``roll`` the rotation about the optical axis (radians, as in
    :meth:`TsaiCamera.from_mount`). Frames are taken at ``phase_s + k / rate_hz`` and arrive
    ``latency_s`` later.
    """

    id: str
    position: tuple[float, float, float]
    yaw: float
    pitch: float
    roll: float = 0.0
    intrinsics: TsaiIntrinsics = DEFAULT_INTRINSICS
    rate_hz: float = 10.0
    latency_s: float = 0.1
    phase_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ValueError(f"camera {self.id!r}: id must be a non-empty string")
        where = f"camera {self.id!r}"
        try:
            position = tuple(float(v) for v in self.position)
        except (TypeError, ValueError):
            raise ValueError(f"{where}: position must be three numbers (x, y, z), got {self.position!r}") from None
        if len(position) != 3 or not all(math.isfinite(v) for v in position):
            raise ValueError(f"{where}: position must be three finite numbers (x, y, z), got {self.position!r}")
        if position[2] <= 0:
            raise ValueError(f"{where}: position z (mount height) must be > 0, got {position[2]}")
        object.__setattr__(self, "position", position)
        for name in ("yaw", "pitch", "roll"):
            value = getattr(self, name)
            if not _is_finite_number(value):
                raise ValueError(f"{where}: {name} must be a finite number, got {value!r}")
        if not -math.pi / 2 <= self.pitch <= math.pi / 2:
            raise ValueError(f"{where}: pitch must lie in [-pi/2, pi/2], got {self.pitch}")
        if not isinstance(self.intrinsics, TsaiIntrinsics):
            raise ValueError(f"{where}: intrinsics must be a TsaiIntrinsics, got {type(self.intrinsics).__name__}")
        if not (_is_finite_number(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"{where}: rate_hz must be > 0, got {self.rate_hz!r}")
        if not (_is_finite_number(self.latency_s) and self.latency_s >= 0):
            raise ValueError(f"{where}: latency_s must be >= 0, got {self.latency_s!r}")
        if not (_is_finite_number(self.phase_s) and 0 <= self.phase_s < 1.0 / self.rate_hz):
            raise ValueError(f"{where}: phase_s must lie in [0, 1/rate_hz), got {self.phase_s!r}")

    def camera(self) -> TsaiCamera:
        """The Tsai camera these mount parameters define."""
        return TsaiCamera.from_mount(self.intrinsics, self.position, self.yaw, self.pitch, self.roll)

    # ------------------------------------------------------------------ timing
    def frame_times(self, t0: float, t1: float) -> NDArray[np.float64]:
        """Capture stamps in ``[t0, t1)``. Successive ticks ``[t0, t1)``, ``[t1, t2)`` share no
        stamp and miss none (stamps are computed from the frame index, so they do not drift)."""
        k0, k1 = self._frame_indices(t0, t1)
        return self.phase_s + np.arange(k0, k1, dtype=np.float64) / self.rate_hz

    def frame_count(self, t0: float, t1: float) -> int:
        """How many frames :meth:`frame_times` has in ``[t0, t1)``, without building them."""
        k0, k1 = self._frame_indices(t0, t1)
        return max(k1 - k0, 0)

    def _frame_indices(self, t0: float, t1: float) -> tuple[int, int]:
        if not t1 >= t0:
            raise ValueError(f"camera {self.id!r}: need t0 <= t1, got t0={t0}, t1={t1}")
        return (math.ceil((t0 - self.phase_s) * self.rate_hz - 1e-9),
                math.ceil((t1 - self.phase_s) * self.rate_hz - 1e-9))

    def arrival_time(self, stamp: float) -> float:
        return stamp + self.latency_s

    def capture_schedule(self, t0: float, t1: float) -> list[tuple[float, float]]:
        """(stamp, arrival) of each frame *taken* during the tick ``[t0, t1)``: the simulator
        renders it from the world at ``stamp`` and hands it to the robot at ``arrival``."""
        return [(float(s), float(s) + self.latency_s) for s in self.frame_times(t0, t1)]


@dataclass(frozen=True)
class PrecomputeTimes:
    """Seconds spent building one camera's static data (reported by the benchmark)."""

    rays_s: float
    static_scene_s: float
    visible_floor_s: float
    total_s: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "total_s", self.rays_s + self.static_scene_s + self.visible_floor_s)


class SimCamera:
    """A camera in the simulated world: renders frames and answers truth queries for scoring.

    Built once per camera and map: the pixel rays, the static scene (colour, depth, surface
    kind), a sensor-noise sequence and the true visible floor region are precomputed and
    read-only, so a frame costs only the lighting/noise pass and the moving bodies.

    ``texture_seed`` fixes the floor and wall texture and the noise sequence (a scene looks the
    same in every episode, as a real room does); per-frame randomness (where each row's noise is
    read from) comes from the ``rng`` passed to :meth:`render`. ``noise_sigma`` is the sensor
    noise (grey levels, Gaussian).
    ``gradient_amplitude`` is the relative brightness change across the image of a slow light
    gradient that turns with period ``gradient_period_s`` (daylight through a window).
    ``supersample`` (per axis) antialiases the static scene.
    """

    def __init__(
        self,
        spec: CameraSpec,
        grid: OccupancyGrid,
        wall_height: float = 3.0,
        texture_seed: int = 0,
        robot: look.RobotAppearance = look.DEFAULT_ROBOT,
        noise_sigma: float = 2.0,
        gradient_amplitude: float = 0.06,
        gradient_period_s: float = 240.0,
        supersample: int = 2,
    ) -> None:
        _check_camera_settings(spec, grid, wall_height, noise_sigma, gradient_amplitude, gradient_period_s, supersample)
        self.spec = spec
        self.grid = grid
        self.wall_height = float(wall_height)
        self.robot = robot
        self.noise_sigma = float(noise_sigma)
        self.gradient_amplitude = float(gradient_amplitude)
        self.gradient_period_s = float(gradient_period_s)
        self.true_camera: TsaiCamera = spec.camera()
        """The truth: only the simulator and scoring may read it."""
        self._has_ceiling = spec.position[2] < self.wall_height
        intr = spec.intrinsics
        self.width, self.height = intr.width, intr.height

        self.precompute_times = self._precompute(supersample, texture_seed)
        noise_rng = np.random.default_rng(np.random.SeedSequence([int(texture_seed), 0x6E6F697365]))
        self._noise = _readonly(noise_rng.normal(0.0, self.noise_sigma, size=_NOISE_SEQUENCE).astype(np.float32))
        self._camera_params = self._camera_vector()
        self._person_params = np.array(
            [
                look.PERSON_LEG_TOP, look.PERSON_LEG_RADIUS, look.PERSON_HEAD_RADIUS, look.PERSON_NECK_GAP,
                look.AMBIENT, *_unit(look.LIGHT_DIRECTION),
            ]
        )
        self._label = np.zeros((self.height, self.width), dtype=np.int16)
        self._no_offsets = np.zeros(self.height, dtype=np.int64)
        self._robot_template = np.zeros(kernels.ROBOT_PARAMS_SIZE)
        self._robot_template[:7] = [1.0, 0.0, 0.0, 0.0, robot.body_radius, robot.body_height, robot.marker_radius]
        self._robot_template[7:] = np.concatenate([robot.body_bgr, robot.top_bgr, robot.bumper_bgr, robot.marker_bgr])
        self._absent_robot = _readonly(np.zeros(kernels.ROBOT_PARAMS_SIZE))
        self._empty_foreground = _readonly(np.zeros((self.height, self.width), dtype=bool))
        self._untouched_mask = np.zeros((self.height, self.width), dtype=bool)  # never written: marker-only pass

    def _precompute(self, supersample: int, texture_seed: int) -> PrecomputeTimes:
        """The per-pixel rays, the static scene's image and the visible floor, made once."""
        grid = self.grid
        started = time.perf_counter()
        self._rays = _readonly(np.ascontiguousarray(self._rays_at(0.0, 0.0)))
        offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
        sub_rays = np.stack([self._rays_at(du, dv) for dv in offsets for du in offsets])
        rays_done = time.perf_counter()

        self._blocked = np.ascontiguousarray(grid.blocked, dtype=np.uint8)
        self._static_params, self._static_colours = self._static_parameters()
        tile_index, tile_offset, texture = _textures(texture_seed)
        colour = np.empty((self.height, self.width, 3), dtype=np.float32)
        depth = np.empty((self.height, self.width), dtype=np.float32)
        kind = np.empty((self.height, self.width), dtype=np.int8)
        kernels.render_static(
            self.true_camera.centre, self._rays, sub_rays, self._blocked, self._static_params,
            self._static_colours, tile_index, np.asarray(look.FLOOR_TILE_BGR, dtype=np.float64), tile_offset,
            texture, colour, depth, kind,
        )
        self._static_colour = _readonly(colour)
        self._static_depth = _readonly(depth)
        self.static_kind = _readonly(kind)
        """Per pixel, which static surface it shows (``render_camera.KIND_*``)."""
        static_done = time.perf_counter()

        self.visible_floor_region: NDArray[np.bool_] = _readonly(visible_floor_mask(self.true_camera, grid))
        """Floor cells (``[row, col]`` over the map) the camera sees, line of sight respected: the
        project's one definition, :func:`~coopmcl_env.world.visibility.visible_floor_mask`."""
        floor_done = time.perf_counter()
        return PrecomputeTimes(
            rays_s=rays_done - started, static_scene_s=static_done - rays_done, visible_floor_s=floor_done - static_done
        )

    # ------------------------------------------------------------------ rendering
    def render(
        self,
        robot_pose: ArrayLike | None,
        people_xy: ArrayLike | None = None,
        people_radius: ArrayLike = look.PERSON_RADIUS,
        people_height: ArrayLike = look.PERSON_HEIGHT,
        people_colours: ArrayLike | None = None,
        stamp: float = 0.0,
        rng: np.random.Generator | None = None,
        lighting: float = 1.0,
    ) -> NDArray[np.uint8]:
        """The image (H, W, 3) BGR uint8 the camera takes at ``stamp``.

        ``robot_pose`` (x, y, θ) or None for a scene without the robot; ``people_xy`` (N, 2) with
        per-person or shared radius and height; ``people_colours`` (N, 3) BGR shirts (default:
        the palette in order). ``lighting`` is the global gain of this frame (1 = nominal); the
        slow light gradient follows ``stamp``. Sensor noise is drawn with ``rng``; ``rng=None``
        renders noise-free (tests, reference images).
        """
        if not (_is_finite_number(lighting) and lighting >= 0):
            raise ValueError(f"camera {self.spec.id!r}: lighting must be a finite gain >= 0, got {lighting!r}")
        robot = self._robot_vector(robot_pose)
        people, people_bgr = self._people_arrays(people_xy, people_radius, people_height, people_colours)
        phase = 2.0 * math.pi * float(stamp) / self.gradient_period_s
        light = np.array(
            [lighting, self.gradient_amplitude * math.cos(phase), self.gradient_amplitude * math.sin(phase)]
        )
        use_noise = rng is not None and self.noise_sigma > 0
        pick = self._row_offsets(rng) if use_noise else self._no_offsets
        out = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._label.fill(0)
        kernels.render_frame(
            self._camera_params, self._rays, self._static_colour, self._static_depth, robot, people, people_bgr,
            self._person_params, light, self._noise, pick, use_noise, True, out, self._label,
        )
        return out

    def capture(
        self,
        stamp: float,
        robot_pose: ArrayLike | None,
        people_xy: ArrayLike | None = None,
        people_radius: ArrayLike = look.PERSON_RADIUS,
        people_height: ArrayLike = look.PERSON_HEIGHT,
        people_colours: ArrayLike | None = None,
        rng: np.random.Generator | None = None,
        lighting: float = 1.0,
    ) -> CameraFrame:
        """:meth:`render` wrapped as the message the robot receives, stamped with the capture
        time and the arrival time (capture + latency)."""
        image = self.render(robot_pose, people_xy, people_radius, people_height, people_colours, stamp, rng, lighting)
        image.flags.writeable = False
        return CameraFrame(self.spec.id, float(stamp), self.spec.arrival_time(float(stamp)), image)

    def frame_times(self, t0: float, t1: float) -> NDArray[np.float64]:
        """Capture stamps in ``[t0, t1)`` (see :meth:`CameraSpec.frame_times`)."""
        return self.spec.frame_times(t0, t1)

    def capture_schedule(self, t0: float, t1: float) -> list[tuple[float, float]]:
        """(stamp, arrival) of the frames taken in ``[t0, t1)``."""
        return self.spec.capture_schedule(t0, t1)

    # ------------------------------------------------------------------ truth for scoring
    def labels(
        self,
        robot_pose: ArrayLike | None,
        people_xy: ArrayLike | None = None,
        people_radius: ArrayLike = look.PERSON_RADIUS,
        people_height: ArrayLike = look.PERSON_HEIGHT,
    ) -> NDArray[np.int16]:
        """Per pixel, what it shows: ``render_camera.LABEL_STATIC`` (0), ``LABEL_ROBOT``,
        ``LABEL_MARKER``, or ``LABEL_PERSON0 + i`` for person ``i``; exactly the pixels
        :meth:`render` draws."""
        robot = self._robot_vector(robot_pose)
        people, people_bgr = self._people_arrays(people_xy, people_radius, people_height, None)
        label = np.zeros((self.height, self.width), dtype=np.int16)
        dummy_out = np.empty((1, 1, 3), dtype=np.uint8)
        kernels.render_frame(
            self._camera_params, self._rays, self._static_colour, self._static_depth, robot, people, people_bgr,
            self._person_params, np.ones(3), self._noise, self._no_offsets, False, False, dummy_out, label,
        )
        return label

    def marker_pixel(self, robot_pose: ArrayLike) -> NDArray[np.float64]:
        """Where the centre of the robot's marker projects (Xf, Yf), whether or not it is seen;
        NaN behind the camera."""
        pose = np.asarray(robot_pose, dtype=np.float64)
        return self.true_camera.project(np.array([pose[0], pose[1], self.robot.marker_height]))

    def marker_mask(
        self,
        robot_pose: ArrayLike,
        people_xy: ArrayLike | None = None,
        people_radius: ArrayLike = look.PERSON_RADIUS,
        people_height: ArrayLike = look.PERSON_HEIGHT,
    ) -> NDArray[np.bool_]:
        """Pixels that show the marker (occlusions by walls and people respected)."""
        return self.labels(robot_pose, people_xy, people_radius, people_height) == kernels.LABEL_MARKER

    def marker_in_view(
        self,
        robot_pose: ArrayLike,
        people_xy: ArrayLike | None = None,
        people_radius: ArrayLike = look.PERSON_RADIUS,
        people_height: ArrayLike = look.PERSON_HEIGHT,
        min_pixels: int = 1,
        labels: NDArray[np.int16] | None = None,
    ) -> bool:
        """Whether the camera sees the marker: its centre projects into the image, the line of
        sight to the centre crosses no wall and no person, and at least ``min_pixels`` marker
        pixels are visible. ``labels`` may pass this scene's :meth:`labels`, computed already."""
        pixel = self.marker_pixel(robot_pose)
        if not bool(self.true_camera.in_image(pixel)):
            return False
        people, _ = self._people_arrays(people_xy, people_radius, people_height, None)
        if self._marker_sight_blocked(np.asarray(robot_pose, dtype=np.float64), people):
            return False
        if labels is None:
            labels = self.labels(robot_pose, people_xy, people_radius, people_height)
        return int(np.count_nonzero(labels == kernels.LABEL_MARKER)) >= min_pixels

    def geometric_truth(
        self,
        robot_pose: NDArray[np.float64],
        people: NDArray[np.float64],
        min_marker_pixels: int = 1,
        defer_foreground: bool = False,
    ) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_] | Callable[[], NDArray[np.bool_]]]:
        """What the geometric detector model needs from one frame, from the bodies' bounding
        boxes (no label image): the marker's true pixel if :meth:`marker_in_view` holds with
        ``min_marker_pixels`` (else None), and the read-only people mask :meth:`foreground_mask`
        — the same answers as those methods give.

        ``defer_foreground``: return the mask as a function of no arguments that computes it
        (for :attr:`CameraDetection.foreground`, which resolves it on first use): the people
        pass is most of the cost, and the robot's filter needs the mask only for the negative
        reports it folds in. The marker is then counted in the robot's box alone.

        ``robot_pose`` is a finite (x, y, θ) and ``people`` the (N, 4) array of
        :func:`people_geometry`, both checked by the caller (the simulator, once per tick).
        A frame that shows no person gets one shared all-False mask."""
        robot = self._robot_template.copy()
        robot[1:4] = robot_pose
        if defer_foreground:
            n_marker, _ = kernels.truth_view(
                self._camera_params, self._rays, self._static_depth, robot, people, self._person_params,
                self._untouched_mask, True,
            )
            foreground = functools.partial(self._people_mask, robot, people) if people.shape[0] else (
                self._empty_foreground
            )
        else:
            n_marker, foreground = self._truth_pass(robot, people)
        # marker_in_view's tests, cheapest first (they are all required): enough marker pixels,
        # the centre inside the image, no wall and no person on the line of sight to it.
        if n_marker < min_marker_pixels:
            return None, foreground
        pixel = self.marker_pixel(robot_pose)
        if not bool(self.true_camera.in_image(pixel)) or self._marker_sight_blocked(robot_pose, people):
            return None, foreground
        return pixel, foreground

    def _truth_pass(self, robot: NDArray[np.float64], people: NDArray[np.float64]) -> tuple[int, NDArray[np.bool_]]:
        """(marker pixels, read-only people mask) from the full pass of :func:`kernels.truth_view`."""
        foreground = np.zeros((self.height, self.width), dtype=bool)
        n_marker, n_person = kernels.truth_view(
            self._camera_params, self._rays, self._static_depth, robot, people, self._person_params, foreground
        )
        if n_person == 0:
            return n_marker, self._empty_foreground
        foreground.flags.writeable = False
        return n_marker, foreground

    def _people_mask(self, robot: NDArray[np.float64], people: NDArray[np.float64]) -> NDArray[np.bool_]:
        return self._truth_pass(robot, people)[1]

    def foreground_mask(
        self,
        robot_pose: ArrayLike | None,
        people_xy: ArrayLike | None,
        people_radius: ArrayLike = look.PERSON_RADIUS,
        people_height: ArrayLike = look.PERSON_HEIGHT,
    ) -> NDArray[np.bool_]:
        """The true image mask of people pixels (what background subtraction should find, the
        robot's own blob excluded; the robot still hides people behind it)."""
        return self.labels(robot_pose, people_xy, people_radius, people_height) >= kernels.LABEL_PERSON0

    def occluded_floor_region(
        self,
        people_xy: ArrayLike | None,
        people_radius: ArrayLike = look.PERSON_RADIUS,
        people_height: ArrayLike = look.PERSON_HEIGHT,
    ) -> NDArray[np.bool_]:
        """Cells of :attr:`visible_floor_region` the camera cannot see at this moment because a
        person stands in the line of sight (the floor under and behind the person)."""
        people, _ = self._people_arrays(people_xy, people_radius, people_height, None)
        origin_x, origin_y, resolution, _, _ = self._grid_frame()
        return kernels.floor_cells_behind_people(
            self.true_camera.centre, self.visible_floor_region, origin_x, origin_y, resolution, people,
            self._person_params,
        )

    @property
    def static_depth(self) -> NDArray[np.float32]:
        """Distance (m) along each pixel's ray to the floor, walls or ceiling (read-only)."""
        return self._static_depth

    @property
    def pixel_rays(self) -> NDArray[np.float64]:
        """Unit viewing direction of each pixel centre in the world (H, W, 3), read-only."""
        return self._rays

    # ------------------------------------------------------------------ internals
    def _marker_sight_blocked(self, pose: NDArray[np.float64], people: NDArray[np.float64]) -> bool:
        """Whether a wall or a person ((N, 4) rows x, y, radius, height) crosses the line of
        sight from the optical centre to the centre of the marker of a robot at ``pose``."""
        target = np.array([pose[0], pose[1], self.robot.marker_height])
        centre = self.true_camera.centre
        offset = target - centre
        dist = float(np.linalg.norm(offset))
        d = offset / dist
        t_wall, *_ = kernels.march_static(
            centre[0], centre[1], centre[2], d[0], d[1], d[2], self._blocked, *self._grid_frame(),
        )
        if t_wall < dist:
            return True
        return bool(
            kernels.ray_blocked_by_people(
                centre[0], centre[1], centre[2], d[0], d[1], d[2], dist * (1.0 - 1e-9), people, self._person_params
            )
        )

    def _row_offsets(self, rng: np.random.Generator) -> NDArray[np.int64]:
        """Where each image row's noise starts in the noise sequence: fresh per frame, so
        frames' noise is independent in practice, at the cost of one small draw."""
        return rng.integers(0, self._noise.size - 3 * self.width, size=self.height)

    def _rays_at(self, du: float, dv: float) -> NDArray[np.float64]:
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        return self.true_camera.pixel_rays(np.stack([u + du, v + dv], axis=-1))

    def _grid_frame(self) -> tuple[float, float, float, float, bool]:
        return (
            self.grid.origin[0], self.grid.origin[1], self.grid.resolution, self.wall_height, self._has_ceiling,
        )

    def _static_parameters(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        params = np.array(
            [
                *self._grid_frame()[:4], float(self._has_ceiling), look.FLOOR_TILE_SIZE, look.FLOOR_JOINT_WIDTH,
                look.WALL_BASEBOARD_HEIGHT, look.DOOR_FRAME_WIDTH, 10.0, 4.0, 0.01, look.AMBIENT,
                *_unit(look.LIGHT_DIRECTION),
            ]
        )
        assert params.size == kernels.STATIC_PARAMS_SIZE
        colours = np.array(
            [
                look.FLOOR_JOINT_BGR, look.WALL_BGR, look.WALL_BASEBOARD_BGR, look.WALL_TOP_BGR, look.CEILING_BGR,
                look.SKY_BGR, look.DOOR_FRAME_BGR,
            ],
            dtype=np.float64,
        )
        return params, colours

    def _camera_vector(self) -> NDArray[np.float64]:
        cam = self.true_camera
        intr = cam.intrinsics
        # The pyramid around every pixel-centre ray (camera frame, slopes xc/zc and yc/zc), grown
        # by a hair: the kernels skip bodies entirely outside it.
        d = self._rays @ cam.rotation.T
        slope_x, slope_y = d[..., 0] / d[..., 2], d[..., 1] / d[..., 2]
        margin = 1e-6 * (1.0 + float(np.abs(slope_x).max() + np.abs(slope_y).max()))
        frustum = [slope_x.min() - margin, slope_x.max() + margin, slope_y.min() - margin, slope_y.max() + margin]
        vector = np.concatenate(
            [
                cam.rotation.ravel(), cam.translation, cam.centre,
                [intr.f, intr.kappa1, intr.cx, intr.cy, intr.sx, intr.dpx, intr.dpy, intr.width, intr.height],
                frustum,
            ]
        )
        assert vector.size == kernels.CAMERA_PARAMS_SIZE
        return vector

    def _robot_vector(self, robot_pose: ArrayLike | None) -> NDArray[np.float64]:
        if robot_pose is None:
            return self._absent_robot
        pose = np.asarray(robot_pose, dtype=np.float64)
        if pose.shape != (3,) or not all_finite(pose):
            raise ValueError(f"camera {self.spec.id!r}: robot_pose must be finite (x, y, theta), got {pose!r}")
        vector = self._robot_template.copy()
        vector[1:4] = pose
        return vector

    def _people_arrays(
        self,
        people_xy: ArrayLike | None,
        people_radius: ArrayLike,
        people_height: ArrayLike,
        people_colours: ArrayLike | None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        where = f"camera {self.spec.id!r}"
        people = people_geometry(people_xy, people_radius, people_height, where)
        n = people.shape[0]
        index = np.arange(n)
        colours = np.empty((n, 4, 3))
        if people_colours is None:
            colours[:, 0] = np.asarray(look.SHIRT_PALETTE, dtype=np.float64)[index % len(look.SHIRT_PALETTE)]
        else:
            shirts = np.asarray(people_colours, dtype=np.float64).reshape(-1, 3)
            if shirts.shape[0] != n:
                raise ValueError(f"{where}: people_colours has {shirts.shape[0]} rows for {n} people")
            colours[:, 0] = shirts
        colours[:, 1] = np.asarray(look.TROUSERS_PALETTE, dtype=np.float64)[index % len(look.TROUSERS_PALETTE)]
        colours[:, 2] = np.asarray(look.SKIN_PALETTE, dtype=np.float64)[(index * 3 + 1) % len(look.SKIN_PALETTE)]
        colours[:, 3] = np.asarray(look.HAIR_PALETTE, dtype=np.float64)[(index * 5 + 2) % len(look.HAIR_PALETTE)]
        return people, colours


def people_geometry(
    people_xy: ArrayLike | None,
    people_radius: ArrayLike = look.PERSON_RADIUS,
    people_height: ArrayLike = look.PERSON_HEIGHT,
    where: str = "camera",
) -> NDArray[np.float64]:
    """(N, 4) rows x, y, radius, height of the people (per-person or shared radius and
    height), as the kernels take them; ``ValueError`` unless positions are finite and radii and
    heights > 0. The simulator builds it once per tick for all its cameras."""
    xy = np.zeros((0, 2)) if people_xy is None else np.asarray(people_xy, dtype=np.float64).reshape(-1, 2)
    people = people_geometry_checked(xy, people_radius, people_height)
    if not all_finite(people) or (people[:, 2:] <= 0).any():
        raise ValueError(f"{where}: people positions must be finite, radii and heights > 0")
    return people


def people_geometry_checked(
    people_xy: NDArray[np.float64], people_radius: ArrayLike, people_height: ArrayLike
) -> NDArray[np.float64]:
    """:func:`people_geometry` of people already checked — the simulator's crowd, once per
    tick: (P, 2) float64 positions, finite; radii and heights > 0."""
    people = np.empty((people_xy.shape[0], 4))
    people[:, :2] = people_xy
    people[:, 2] = people_radius  # one shared value or one per person
    people[:, 3] = people_height
    return people


def _textures(seed: int) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float32]]:
    """Deterministic floor/wall texture from ``seed``: which tile colour each tile gets, a
    per-tile brightness offset, and a smooth fine-grain noise (carpet, plaster) in [-1, 1]."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x74657874]))
    tile_index = rng.integers(0, len(look.FLOOR_TILE_BGR), size=(_TEXTURE_TABLE, _TEXTURE_TABLE))
    tile_offset = rng.uniform(-6.0, 6.0, size=(_TEXTURE_TABLE, _TEXTURE_TABLE))
    grain = rng.normal(size=(_NOISE_TEXTURE, _NOISE_TEXTURE)).astype(np.float32)
    pad = 8
    grain = cv2.GaussianBlur(np.pad(grain, pad, mode="wrap"), (0, 0), sigmaX=1.2)[pad:-pad, pad:-pad]
    grain /= max(float(grain.std()), 1e-9)
    grain = np.clip(grain / 2.5, -1.0, 1.0).astype(np.float32)
    return tile_index.astype(np.int64), tile_offset, np.ascontiguousarray(grain)


def _unit(v: tuple[float, float, float]) -> NDArray[np.float64]:
    a = np.asarray(v, dtype=np.float64)
    return a / np.linalg.norm(a)


def _is_finite_number(value: object) -> bool:
    try:
        return math.isfinite(float(value))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


def _readonly(a: NDArray) -> NDArray:
    a.flags.writeable = False
    return a


def _check_camera_settings(
    spec: CameraSpec,
    grid: OccupancyGrid,
    wall_height: float,
    noise_sigma: float,
    gradient_amplitude: float,
    gradient_period_s: float,
    supersample: int,
) -> None:
    """Refuse a simulated camera's settings that cannot render: each error names the camera."""
    where = f"camera {spec.id!r}"
    if not (_is_finite_number(wall_height) and wall_height > 0):
        raise ValueError(f"{where}: wall_height must be > 0, got {wall_height!r}")
    if not (_is_finite_number(noise_sigma) and noise_sigma >= 0):
        raise ValueError(f"{where}: noise_sigma must be >= 0, got {noise_sigma!r}")
    if not (_is_finite_number(gradient_amplitude) and 0 <= gradient_amplitude < 1):
        raise ValueError(f"{where}: gradient_amplitude must lie in [0, 1), got {gradient_amplitude!r}")
    if not (_is_finite_number(gradient_period_s) and gradient_period_s > 0):
        raise ValueError(f"{where}: gradient_period_s must be > 0, got {gradient_period_s!r}")
    if int(supersample) != supersample or supersample < 1:
        raise ValueError(f"{where}: supersample must be a positive integer, got {supersample!r}")
    x, y, _ = spec.position
    x0, y0 = grid.origin
    if not (x0 <= x < x0 + grid.width_m and y0 <= y < y0 + grid.height_m):
        raise ValueError(f"{where}: position ({x}, {y}) lies outside the map {grid.name!r}")
