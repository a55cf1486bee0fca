"""One episode as an MCAP file with the Foxglove schemas, on the simulated clock.

Every message's log time is the simulated time (ns from the episode's reset) at which the robot
received it — camera reports at their arrival, everything else at its stamp — and its
``timestamp`` the time it was taken, so Foxglove's timeline replays the episode as the robot
lived it. Topics (``<id>``: each camera):

========================  =================  =======================================================
topic                     schema             what
========================  =================  =======================================================
``/map``                  Grid               the map (RGBA: free white, walls black, unknown grey;
                                             ``occupancy``: 0 / 100 / -1), once
``/camera/<id>/view``     Grid               the floor the robot's *calibrated* model of the camera
                                             says it sees (tinted, transparent elsewhere), once
``/cameras``              SceneUpdate        the calibrated camera centres, once; on each positive
                                             report a ray to where the model puts the robot
``/tf``                   FrameTransforms    ``map`` → ``base_link`` (the true pose) at each scan
                                             and step
``/truth/pose``           PoseInFrame        the true pose, each step
``/estimate/pose``        PoseInFrame        the belief's weighted mean, each step
``/estimate/particles``   PosesInFrame       every particle, each step
``/odometry``             PoseInFrame        the odometry frame's pose (``odom``), each increment
``/scan``                 LaserScan          each scan, in ``base_link``
``/camera/<id>/image``    CompressedImage    each camera frame (JPEG); geometric mode: see below
``/camera/<id>/annotations`` ImageAnnotations   the marker the detector found, on the image
``/camera/<id>/detection`` JSON              each report: seen or not, pixel, confidence, folded in
``/reward``               JSON               the step's reward terms and their sum
``/status``               JSON               time, entropy, errors, spread, action, command, success
========================  =================  =======================================================

In image mode the camera images are the frames the robot received. In geometric mode the robot
receives detections only, and so does the recording by default (no ``/camera/<id>/image``):
rendering a view per report costs more than all the rest of the recording (docs/watching.md).
``camera_images=True`` renders them anyway, noise-free at each report, for display only, as the
video's insets do.
"""

from __future__ import annotations

import functools
import json
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

from filters.mcl.filter import UpdateResult
from filters.messages import CameraDetection, CameraFrame, LaserScan, OdometryIncrement
from filters.runtime import RuntimeListener

if TYPE_CHECKING:
    from coopmcl_env.envs.base import CoopMCLEnv

MCAP_TOPICS: tuple[str, ...] = (
    "/map",
    "/cameras",
    "/tf",
    "/truth/pose",
    "/estimate/pose",
    "/estimate/particles",
    "/odometry",
    "/scan",
    "/reward",
    "/status",
)
"""The topics of every recording; each camera adds ``/camera/<id>/{view,annotations,detection}``
and, with images, ``/camera/<id>/image``."""

CAMERA_TOPICS: tuple[str, ...] = ("view", "annotations", "detection")

_CAMERA_RGBA = [(66, 135, 245), (245, 130, 48), (60, 180, 75), (145, 30, 180)]


def _object_schema(title: str | None, **properties: str | dict[str, Any]) -> dict[str, Any]:
    """The JSON schema of an object (one of the recorder's message types when titled): each
    property a JSON type by name (``"number"``) or a schema of its own."""
    schema: dict[str, Any] = {"type": "object"} if title is None else {"type": "object", "title": title}
    schema["properties"] = {name: {"type": t} if isinstance(t, str) else t for name, t in properties.items()}
    return schema


_NUMBERS_OR_NULL = {"type": ["array", "null"], "items": {"type": "number"}}
_REWARD_SCHEMA = _object_schema(
    "coopmcl.Reward", total="number", terms={"type": "object", "additionalProperties": {"type": "number"}}
)
_STATUS_SCHEMA = _object_schema(
    "coopmcl.Status",
    time_s="number", step="integer", entropy="number", pose_error_m="number", heading_error_deg="number",
    spread_m="number", ess="number", collisions="integer", is_success="boolean", action={},
    command=_object_schema(None, v="number", w="number"),
)
_DETECTION_SCHEMA = _object_schema(
    "coopmcl.CameraDetection",
    camera_id="string", stamp_s="number", arrival_s="number", detected="boolean",
    pixel=_NUMBERS_OR_NULL, floor_xy=_NUMBERS_OR_NULL, confidence="number", folded="boolean",
    affected_particles={"type": ["integer", "null"]},
)


def _timed(hook: Callable[..., None]) -> Callable[..., None]:
    """A recorder's hook that adds its wall time to ``busy_s`` (what recording costs a step)."""

    @functools.wraps(hook)
    def timed(self: EpisodeMcap, *args: Any) -> None:
        started = time.perf_counter()
        hook(self, *args)
        self.busy_s += time.perf_counter() - started

    return timed


def _ns(t: float) -> int:
    return max(0, round(float(t) * 1e9))


class EpisodeMcap(RuntimeListener):
    """The MCAP writer of one episode of ``env`` (a coopmcl env, reset or about to be).

    Attach it to the robot's runtime (:class:`filters.runtime.ListenerFanout`) for the messages,
    call :meth:`start` once the episode is reset, :meth:`record_step` after each step and
    :meth:`close` at the end. Each recorder has its own SDK context, so recordings of several
    envs in one process do not mix.

    Args:
        path: the ``.mcap`` to write (replaced if it exists).
        env: the env recorded (read for the map, cameras, truth and belief).
        camera_images: in geometric mode, render each reporting camera's view (see the module
            docstring); ignored in image mode, where the received frames are recorded.
        jpeg_quality: JPEG quality of the camera images.
    """

    def __init__(
        self, path: str | Path, env: CoopMCLEnv, camera_images: bool = False, jpeg_quality: int = 80
    ) -> None:
        import foxglove
        from foxglove import channels as ch
        from foxglove.mcap import MCAPWriteOptions

        self.path = Path(path)
        self.env = env
        self.image_mode = env.config["cameras"]["mode"] == "image"
        self.render_cameras = bool(camera_images) and not self.image_mode
        self.images = self.image_mode or self.render_cameras
        self.jpeg_quality = int(jpeg_quality)
        self.messages = 0
        self.busy_s = 0.0  # wall time spent in the hooks, encoding and writing
        self._last_ns = 0
        self._context = foxglove.Context()
        self._writer: Any = foxglove.open_mcap(
            self.path,
            allow_overwrite=True,
            context=self._context,
            writer_options=MCAPWriteOptions(compression_threads=0),
        )
        ctx = self._context
        self._map = ch.GridChannel("/map", context=ctx)
        self._scene = ch.SceneUpdateChannel("/cameras", context=ctx)
        self._tf = ch.FrameTransformsChannel("/tf", context=ctx)
        self._truth = ch.PoseInFrameChannel("/truth/pose", context=ctx)
        self._estimate = ch.PoseInFrameChannel("/estimate/pose", context=ctx)
        self._particles = ch.PosesInFrameChannel("/estimate/particles", context=ctx)
        self._odometry = ch.PoseInFrameChannel("/odometry", context=ctx)
        self._scan = ch.LaserScanChannel("/scan", context=ctx)
        self._reward = foxglove.Channel("/reward", schema=_REWARD_SCHEMA, context=ctx)
        self._status = foxglove.Channel("/status", schema=_STATUS_SCHEMA, context=ctx)
        self._views: dict[str, Any] = {}
        self._images: dict[str, Any] = {}
        self._annotations: dict[str, Any] = {}
        self._detections: dict[str, Any] = {}
        for cid in env.camera_ids:
            self._views[cid] = ch.GridChannel(f"/camera/{cid}/view", context=ctx)
            if self.images:
                self._images[cid] = ch.CompressedImageChannel(f"/camera/{cid}/image", context=ctx)
            self._annotations[cid] = ch.ImageAnnotationsChannel(f"/camera/{cid}/annotations", context=ctx)
            self._detections[cid] = foxglove.Channel(
                f"/camera/{cid}/detection", schema=_DETECTION_SCHEMA, context=ctx
            )

    # ------------------------------------------------------------------ the clock
    def _log(self, channel: Any, message: Any, t: float) -> None:
        """Log at simulated time ``t``, never before the previous message (time-ordered file)."""
        self._last_ns = max(self._last_ns, _ns(t))
        channel.log(message, log_time=self._last_ns)
        self.messages += 1

    # ------------------------------------------------------------------ static topics
    @_timed
    def start(self) -> None:
        """The episode's static topics (map, calibrated views, cameras) and its first state."""
        from foxglove import messages as fm

        env = self.env
        grid = env.scenario.grid
        stamp = _timestamp(env.time)
        origin = _pose(grid.origin[0], grid.origin[1], 0.0)
        cell = fm.Vector2(x=grid.resolution, y=grid.resolution)
        rgba = np.full((*grid.shape, 4), (160, 160, 160, 255), dtype=np.uint8)
        rgba[grid.free] = (250, 250, 250, 255)
        rgba[grid.occupied] = (20, 20, 20, 255)
        occupancy = np.where(grid.free, 0, np.where(grid.occupied, 100, -1)).astype(np.int8)
        cells = np.concatenate([rgba, occupancy.view(np.uint8)[..., None]], axis=2)
        fields = [_field(name, k, fm.PackedElementFieldNumericType.Uint8) for k, name in
                  enumerate(("red", "green", "blue", "alpha"))]
        fields.append(_field("occupancy", 4, fm.PackedElementFieldNumericType.Int8))
        self._log(self._map, _grid(stamp, origin, cell, cells, fields), env.time)
        rgba_fields = fields[:4]
        entities = []
        for k, cid in enumerate(env.camera_ids):
            colour = _CAMERA_RGBA[k % len(_CAMERA_RGBA)]
            model = env.robot_cameras.get(cid)
            if model is not None:
                view = np.zeros((*grid.shape, 4), dtype=np.uint8)
                view[np.asarray(model.visible_region, dtype=bool)] = (*colour, 110)
                self._log(self._views[cid], _grid(stamp, origin, cell, view, rgba_fields), env.time)
            centre = _camera_centre(env, cid)
            entities.append(
                fm.SceneEntity(
                    timestamp=stamp,
                    frame_id="map",
                    id=f"camera-{cid}",
                    cubes=[fm.CubePrimitive(pose=_pose(centre[0], centre[1], 0.0, z=centre[2]),
                                            size=fm.Vector3(x=0.3, y=0.3, z=0.3), color=_colour(colour))],
                    texts=[fm.TextPrimitive(pose=_pose(centre[0], centre[1], 0.0, z=centre[2] + 0.4), billboard=True,
                                            font_size=14.0, scale_invariant=True, color=_colour(colour),
                                            text=cid + ("" if model is not None else " (not calibrated)"))],
                )
            )
        if entities:
            self._log(self._scene, fm.SceneUpdate(entities=entities), env.time)
        self._record_state(None, None, None)

    # ------------------------------------------------------------------ the runtime's messages
    @_timed
    def on_odometry(self, increment: OdometryIncrement) -> None:
        p = increment.pose
        message = _pose_in_frame(increment.stamp, "odom", p)
        self._log(self._odometry, message, increment.stamp)

    @_timed
    def on_scan(self, scan: LaserScan, result: UpdateResult) -> None:
        from foxglove import messages as fm

        self._log_transform(scan.stamp)
        n = len(scan.ranges)
        message = fm.LaserScan(
            timestamp=_timestamp(scan.stamp),
            frame_id="base_link",
            pose=_pose(0.0, 0.0, 0.0),
            start_angle=float(scan.angle_min),
            end_angle=float(scan.angle_min + scan.angle_increment * (n - 1)),
            ranges=np.asarray(scan.ranges, dtype=np.float64).tolist(),
        )
        self._log(self._scan, message, scan.stamp)

    @_timed
    def on_frame(self, frame: CameraFrame) -> None:
        self._log_image(frame.camera_id, frame.image, frame.stamp, frame.arrival_stamp)

    @_timed
    def on_detection(self, detection: CameraDetection, result: UpdateResult | None) -> None:
        from foxglove import messages as fm

        env, cid, t = self.env, detection.camera_id, detection.arrival_stamp
        if self.render_cameras and cid in env.world.cameras:
            xy, radii, heights, colours = env.world.people_state()
            image = env.world.cameras[cid].render(
                env.world.true_pose, xy, radii, heights, colours, stamp=detection.stamp, rng=None
            )
            self._log_image(cid, image, detection.stamp, t)
        pixel = None if detection.marker_pixel is None else np.asarray(detection.marker_pixel, dtype=np.float64)
        floor = None
        model = env.robot_cameras.get(cid)
        if pixel is not None and model is not None:
            where = np.asarray(model.pixel_to_world(pixel), dtype=np.float64).reshape(-1)
            floor = where[:2].tolist() if np.all(np.isfinite(where[:2])) else None
        record = {
            "camera_id": cid,
            "stamp_s": float(detection.stamp),
            "arrival_s": float(detection.arrival_stamp),
            "detected": pixel is not None,
            "pixel": None if pixel is None else pixel.tolist(),
            "floor_xy": floor,
            "confidence": float(detection.confidence),
            "folded": result is not None,
            "affected_particles": None if result is None else int(result.affected),
        }
        self._log(self._detections[cid], record, t)
        circles = []
        if pixel is not None:
            k = env.camera_ids.index(cid)
            circles.append(
                fm.CircleAnnotation(
                    timestamp=_timestamp(detection.stamp),
                    position=fm.Point2(x=float(pixel[0]), y=float(pixel[1])),
                    diameter=18.0,
                    thickness=2.0,
                    outline_color=_colour(_CAMERA_RGBA[k % len(_CAMERA_RGBA)]),
                    fill_color=fm.Color(r=0.0, g=0.0, b=0.0, a=0.0),
                )
            )
        annotations = fm.ImageAnnotations(timestamp=_timestamp(detection.stamp), circles=circles)
        self._log(self._annotations[cid], annotations, t)
        if floor is not None:
            centre = _camera_centre(env, cid)
            k = env.camera_ids.index(cid)
            ray = fm.SceneEntity(
                timestamp=_timestamp(detection.stamp),
                frame_id="map",
                id=f"ray-{cid}",
                lifetime=fm.Duration(1),
                lines=[
                    fm.LinePrimitive(
                        type=fm.LinePrimitiveLineType.LineStrip,
                        thickness=0.05,
                        points=[fm.Point3(x=centre[0], y=centre[1], z=centre[2]), fm.Point3(x=floor[0], y=floor[1])],
                        color=_colour(_CAMERA_RGBA[k % len(_CAMERA_RGBA)]),
                    )
                ],
            )
            self._log(self._scene, fm.SceneUpdate(entities=[ray]), t)

    def _log_image(self, cid: str, bgr: NDArray[np.uint8], stamp: float, t: float) -> None:
        from foxglove import messages as fm

        ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
            raise RuntimeError(f"EpisodeMcap: JPEG encoding of a {cid} frame failed")
        message = fm.CompressedImage(timestamp=_timestamp(stamp), frame_id=f"camera_{cid}", data=jpeg.tobytes(),
                                     format="jpeg")
        self._log(self._images[cid], message, t)

    def _log_transform(self, t: float) -> None:
        from foxglove import messages as fm

        p = self.env.world.true_pose
        transform = fm.FrameTransform(
            timestamp=_timestamp(t),
            parent_frame_id="map",
            child_frame_id="base_link",
            translation=fm.Vector3(x=float(p[0]), y=float(p[1]), z=0.0),
            rotation=_quaternion(float(p[2])),
        )
        self._log(self._tf, fm.FrameTransforms(transforms=[transform]), t)

    # ------------------------------------------------------------------ per step
    @_timed
    def record_step(self, action: Any, reward: float | None, info: Mapping[str, Any] | None) -> None:
        """The state after a step: poses, particles, reward terms and status, at the env's time."""
        self._record_state(action, reward, info)

    def _record_state(self, action: Any, reward: float | None, info: Mapping[str, Any] | None) -> None:
        """Poses, particles, reward terms (``reward`` None: none yet) and status, at the env's time."""
        from foxglove import messages as fm

        env, t = self.env, self.env.time
        stamp = _timestamp(t)
        self._log_transform(t)
        self._log(self._truth, _pose_in_frame(t, "map", env.world.true_pose), t)
        self._log(self._estimate, _pose_in_frame(t, "map", env.estimate_mean), t)
        poses = env.filter.poses
        half = 0.5 * poses[:, 2]
        particles = [
            fm.Pose(position=fm.Vector3(x=x, y=y, z=0.0), orientation=fm.Quaternion(x=0.0, y=0.0, z=qz, w=qw))
            for x, y, qz, qw in zip(
                poses[:, 0].tolist(), poses[:, 1].tolist(), np.sin(half).tolist(), np.cos(half).tolist(), strict=True
            )
        ]
        self._log(self._particles, fm.PosesInFrame(timestamp=stamp, frame_id="map", poses=particles), t)
        if reward is not None:
            terms = {k: float(v) for k, v in env.last_reward_terms.items()}
            self._log(self._reward, {"total": float(reward), "terms": terms}, t)
        err, heading = env.pose_errors()
        v, w = env.last_command
        status = {
            "time_s": float(t),
            "step": int(env.steps),
            "entropy": float(env.entropy),
            "pose_error_m": float(err),
            "heading_error_deg": math.degrees(heading),
            "spread_m": float(env.spread),
            "ess": float(env.ess),
            "collisions": int(env.collisions),
            "is_success": bool(info["is_success"]) if info is not None else False,
            "action": _plain(action),
            "command": {"v": float(v), "w": float(w)},
        }
        self._log(self._status, status, t)

    @_timed
    def close(self) -> None:
        """Finish the file."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None


# ---------------------------------------------------------------------- message helpers
def _timestamp(t: float) -> Any:
    from foxglove import messages as fm

    ns = _ns(t)
    return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _quaternion(theta: float) -> Any:
    from foxglove import messages as fm

    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * theta), w=math.cos(0.5 * theta))


def _pose(x: float, y: float, theta: float, z: float = 0.0) -> Any:
    from foxglove import messages as fm

    return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=float(z)), orientation=_quaternion(theta))


def _pose_in_frame(t: float, frame: str, pose: NDArray[np.float64]) -> Any:
    from foxglove import messages as fm

    return fm.PoseInFrame(timestamp=_timestamp(t), frame_id=frame, pose=_pose(pose[0], pose[1], float(pose[2])))


def _field(name: str, offset: int, kind: Any) -> Any:
    from foxglove import messages as fm

    return fm.PackedElementField(name=name, offset=offset, type=kind)


def _grid(stamp: Any, origin: Any, cell: Any, cells: NDArray[np.uint8], fields: list[Any]) -> Any:
    """A Grid of (rows, cols, bytes per cell) data, row 0 at the map's origin (y up)."""
    from foxglove import messages as fm

    _, cols, size = cells.shape
    return fm.Grid(
        timestamp=stamp,
        frame_id="map",
        pose=origin,
        column_count=int(cols),
        cell_size=cell,
        row_stride=int(cols * size),
        cell_stride=int(size),
        fields=fields,
        data=np.ascontiguousarray(cells).tobytes(),
    )


def _colour(rgb: tuple[int, int, int], alpha: float = 1.0) -> Any:
    from foxglove import messages as fm

    return fm.Color(r=rgb[0] / 255.0, g=rgb[1] / 255.0, b=rgb[2] / 255.0, a=alpha)


def _camera_centre(env: CoopMCLEnv, cid: str) -> list[float]:
    """Where the robot's calibrated model puts the camera (where it hangs when not calibrated)."""
    model = env.robot_cameras.get(cid)
    centre = getattr(getattr(model, "camera", None), "centre", None) if model is not None else None
    if centre is None:
        centre = env.world.cameras[cid].spec.position
    values = [float(v) for v in np.asarray(centre, dtype=np.float64).ravel()[:3]]
    return values + [0.0] * (3 - len(values))


def _plain(value: Any) -> Any:
    """An action as JSON: numbers and lists of numbers."""
    if value is None:
        return None
    array = np.asarray(value)
    return array.item() if array.ndim == 0 else array.tolist()


def topics_of(camera_ids: tuple[str, ...], images: bool = True) -> list[str]:
    """Every topic of a recording of an env with these cameras (``images``: with camera images)."""
    kinds = (*CAMERA_TOPICS, "image") if images else CAMERA_TOPICS
    return [*MCAP_TOPICS, *(f"/camera/{cid}/{kind}" for cid in camera_ids for kind in kinds)]


def describe(path: str | Path) -> dict[str, Any]:
    """Channels, schemas, message counts and time span of an MCAP file (the ``mcap`` reader)."""
    from mcap.reader import make_reader

    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise ValueError(f"{path}: no summary section (unfinished file?)")
        stats = summary.statistics
        channels = {
            c.topic: {
                "schema": summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "",
                "encoding": c.message_encoding,
                "messages": int(stats.channel_message_counts.get(c.id, 0)),
            }
            for c in summary.channels.values()
        }
    return {
        "messages": int(stats.message_count),
        "start_s": stats.message_start_time / 1e9,
        "end_s": stats.message_end_time / 1e9,
        "channels": json.loads(json.dumps(channels)),
    }
