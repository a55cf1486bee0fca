"""The robot's runtime: its one message loop, from sensor messages to the belief.

    receive(messages):
        for each message, in order:
            odometry increment  →  filter.predict                         (motion model)
            laser scan          →  filter.update_laser                    (laser model)
            camera frame        →  the camera's perception  →  a detection
            camera detection    →  refused if its stamp is impossible (see below); else
                                   filter.update_detection, if the evidence switches let it:
                                   marker seen → positive; not seen → negative, with the
                                   occluded pixels left out unless occlusion is switched off

Every job that runs a robot — the environments, the paper's experiments, the localization runs,
the self-calibration runs, log replay (:func:`replay`) — feeds it through
:meth:`RobotRuntime.receive`, so the
robot is the same robot everywhere. The runtime holds only what a real robot has: its filter
(with the calibrated camera models it was built with), each camera's perception pipeline and the
latest reports. What a job does with a report beyond the belief (count it, collect calibration
pairs, record a trace) it does in a :class:`RuntimeListener`.

Beside the latest scan the runtime keeps the last few (:attr:`RobotRuntime.recent_scans`, what
the laser shield looks at together) and the latest odometry increment, with which a driver
carries a pose forward between estimates.

Camera reports are kept by camera index (:attr:`RobotRuntime.camera_ids`, cameras the robot has
no calibrated model of included): whether a frame came in since :meth:`RobotRuntime.new_step`,
whether the latest saw the marker, and the stamp and pixel of the latest that did.

With ``MCLConfig.camera_defence`` the runtime owns a :class:`~filters.mcl.camera_health.CameraHealth`
(:attr:`RobotRuntime.health`): each report of a calibrated camera is judged against the belief
first, and a detection inconsistent with a concentrated belief, or any report of a quarantined
camera, is not folded in (``before_detection`` is told ``folded=False``); a quarantined camera's
detections feed its online re-calibration instead, after which the runtime's models are the
filter's new ones. :meth:`RobotRuntime.clear` gives the filter back the models it was built with.

A camera report whose stamp the odometry cannot place is refused before anything else sees it:
stamped later than the newest odometry by more than ``MCLConfig.detection_stamp_tolerance`` (a
camera clock ahead of the robot's), or earlier than the oldest odometry the filter keeps (too
late to apply). Refusals are counted per camera (:attr:`RobotRuntime.refused_detections`) and
reported to :meth:`RuntimeListener.on_refused_detection`. Scans the filter refused for carrying
no range information (``UpdateResult.refused``, ``MCLConfig.scan_health``) are counted in
:attr:`RobotRuntime.refused_scans`; while the latest scan is such a one, the camera defence's
laser test has no scan to ask.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from filters.mcl.camera_health import CameraHealth, defence_for
from filters.mcl.camera_interface import CameraModel
from filters.mcl.filter import CoopMCL, UpdateResult
from filters.messages import CameraDetection, CameraFrame, LaserScan, OdometryIncrement
from filters.perception.pipeline import CameraPerception


@dataclass(frozen=True)
class EvidenceSwitches:
    """Which camera evidence the robot folds in: positive detections, negative ones ("not
    seen"), and — for the negative ones — the occlusion masks of background subtraction."""

    positive: bool = True
    negative: bool = True
    occlusion: bool = True


class RuntimeListener:
    """Hooks around the runtime's message loop; each does nothing unless overridden.

    They are called in message order, so the filter a hook reads is the filter as it is at that
    message: ``before_detection`` sees the belief a camera report is about to change,
    ``on_detection`` the belief after it (``result`` is None where the report was not folded in:
    no calibrated model of that camera, or its kind of evidence switched off).
    """

    def on_odometry(self, increment: OdometryIncrement) -> None:
        """After the filter's prediction with ``increment``."""

    def on_frame(self, frame: CameraFrame) -> None:
        """When a camera frame comes in, before its perception (if any) turns it into a report."""

    def on_scan(self, scan: LaserScan, result: UpdateResult) -> None:
        """After the filter weighed ``scan``."""

    def before_detection(self, detection: CameraDetection, folded: bool) -> None:
        """Before a camera report is used; ``folded``: whether the filter will fold it in."""

    def on_detection(self, detection: CameraDetection, result: UpdateResult | None) -> None:
        """After a camera report was used (or not, ``result`` None)."""

    def on_refused_detection(self, detection: CameraDetection, reason: str) -> None:
        """When a camera report is refused for an impossible stamp (``reason``: ``"future"`` or
        ``"too_old"``); nothing else of the runtime sees it."""


class ListenerFanout(RuntimeListener):
    """Several listeners as one: each hook calls the listeners in the order given (a recorder
    beside the job's own listener)."""

    def __init__(self, *listeners: RuntimeListener) -> None:
        self.listeners: tuple[RuntimeListener, ...] = tuple(listeners)

    def on_odometry(self, increment: OdometryIncrement) -> None:
        for listener in self.listeners:
            listener.on_odometry(increment)

    def on_frame(self, frame: CameraFrame) -> None:
        for listener in self.listeners:
            listener.on_frame(frame)

    def on_scan(self, scan: LaserScan, result: UpdateResult) -> None:
        for listener in self.listeners:
            listener.on_scan(scan, result)

    def before_detection(self, detection: CameraDetection, folded: bool) -> None:
        for listener in self.listeners:
            listener.before_detection(detection, folded)

    def on_detection(self, detection: CameraDetection, result: UpdateResult | None) -> None:
        for listener in self.listeners:
            listener.on_detection(detection, result)

    def on_refused_detection(self, detection: CameraDetection, reason: str) -> None:
        for listener in self.listeners:
            listener.on_refused_detection(detection, reason)


_NO_LISTENER = RuntimeListener()

#: How many of the latest scans :attr:`RobotRuntime.recent_scans` keeps (the laser shield's memory).
RECENT_SCANS = 3


class RobotRuntime:
    """The robot's side of a run: its filter, its cameras' perception and its latest reports.

    Args:
        mcl: the robot's filter, built with the robot's calibrated camera models (its
            ``cameras``); the runtime folds in the reports of those cameras only.
        camera_ids: every camera that may report (calibrated or not), in slot order.
        perception: image mode: each camera's pipeline from a frame to a detection; a frame of a
            camera without one is kept as the camera's latest image and not used.
        evidence: the evidence switches.
        listener: the job's hooks (:class:`RuntimeListener`).
    """

    def __init__(
        self,
        mcl: CoopMCL,
        camera_ids: Sequence[str] = (),
        perception: Mapping[str, CameraPerception] | None = None,
        evidence: EvidenceSwitches = EvidenceSwitches(),
        listener: RuntimeListener | None = None,
    ) -> None:
        self.filter = mcl
        #: The robot's calibrated camera models, by id: those the filter was built with.
        self.cameras: Mapping[str, CameraModel] = mcl.cameras
        self.camera_ids: tuple[str, ...] = tuple(camera_ids)
        unknown = sorted(set(self.cameras) - set(self.camera_ids))
        if unknown:
            raise ValueError(f"RobotRuntime: calibrated camera(s) {unknown} are not among camera_ids {self.camera_ids}")
        self.perception: dict[str, CameraPerception] = dict(perception or {})
        self.evidence = evidence
        self.listener = _NO_LISTENER if listener is None else listener
        self._slot = {cid: k for k, cid in enumerate(self.camera_ids)}
        #: The camera defence (``MCLConfig.camera_defence``), or None.
        self.health: CameraHealth | None = defence_for(mcl)
        self._models_version = 0
        self.clear()

    def clear(self) -> None:
        """Forget every report (a new run; the filter is reset by its own ``reset_*``)."""
        n = len(self.camera_ids)
        self.last_scan: LaserScan | None = None
        self.recent_scans: deque[LaserScan] = deque(maxlen=RECENT_SCANS)
        self.last_odometry: OdometryIncrement | None = None
        self.last_frames: dict[str, NDArray[np.uint8]] = {}
        self.frame_now = np.zeros(n, dtype=bool)
        self.detected = np.zeros(n, dtype=bool)
        self.last_positive = np.full(n, -math.inf)
        self.last_pixel: dict[str, NDArray[np.float64]] = {}
        self.positive_updates = 0
        self.negative_updates = 0
        #: Camera reports refused for an impossible stamp since :meth:`clear`, by camera id.
        self.refused_detections: dict[str, int] = {}
        #: Scans the filter refused since :meth:`clear` (no range information in them).
        self.refused_scans = 0
        self._scan_refused = False
        if self.health is not None:
            self.health.clear()
            self._refresh_cameras()

    def _refresh_cameras(self) -> None:
        """Take the filter's camera models again after the defence swapped one."""
        health = self.health
        if health is not None and health.models_version != self._models_version:
            self.cameras = self.filter.cameras
            self._models_version = health.models_version

    def new_step(self) -> None:
        """Start a decision step: no camera has reported in it yet (:attr:`frame_now`)."""
        self.frame_now[:] = False

    def receive(self, messages: Iterable[object]) -> None:
        """Feed the robot its messages, in the order it receives them."""
        f, listener = self.filter, self.listener
        for message in messages:
            if isinstance(message, OdometryIncrement):
                f.predict(message)
                self.last_odometry = message
                if self.health is not None:
                    self.health.on_odometry(message)
                listener.on_odometry(message)
            elif isinstance(message, LaserScan):
                self.last_scan = message
                self.recent_scans.append(message)
                result = f.update_laser(message)
                self._note_scan(result)
                listener.on_scan(message, result)
            elif isinstance(message, CameraFrame):
                self.last_frames[message.camera_id] = message.image
                listener.on_frame(message)
                perception = self.perception.get(message.camera_id)
                if perception is not None:
                    self._use(perception.process(message))
            elif isinstance(message, CameraDetection):
                self._use(message)
            else:
                raise ValueError(f"RobotRuntime.receive: unsupported message type {type(message).__name__}")

    def _note_scan(self, result: UpdateResult) -> None:
        """Count a scan the filter refused, and remember whether the latest one was."""
        self._scan_refused = result.refused
        if result.refused:
            self.refused_scans += 1

    def stamp_problem(self, stamp: float) -> str | None:
        """Why a camera report stamped ``stamp`` cannot be placed by the odometry — ``"future"``
        (later than the newest odometry by more than the filter's ``detection_stamp_tolerance``)
        or ``"too_old"`` (before the oldest odometry it keeps) — or None when it can (and before
        the first odometry, when there is nothing to compare with)."""
        span = self.filter.odometry_span
        if span is None:
            return None
        oldest, newest = span
        if stamp > newest + self.filter.config.detection_stamp_tolerance:
            return "future"
        if stamp < oldest - 1e-9:
            return "too_old"
        return None

    def _use(self, detection: CameraDetection) -> None:
        """Note a camera's report and fold it in as far as the evidence switches allow."""
        slot = self._slot.get(detection.camera_id)
        if slot is None:
            raise ValueError(f"RobotRuntime: a report of camera {detection.camera_id!r}, not one of {self.camera_ids}")
        problem = self.stamp_problem(float(detection.stamp))
        if problem is not None:
            self.refused_detections[detection.camera_id] = self.refused_detections.get(detection.camera_id, 0) + 1
            self.listener.on_refused_detection(detection, problem)
            return
        self.frame_now[slot] = True
        self.detected[slot] = detection.detected
        if detection.detected:
            self.last_positive[slot] = float(detection.stamp)
            self.last_pixel[detection.camera_id] = np.asarray(detection.marker_pixel, dtype=np.float64)
        wanted = self.evidence.positive if detection.detected else self.evidence.negative
        folded = wanted and detection.camera_id in self.cameras
        health = self.health
        if folded and health is not None:
            folded = health.admit(detection, None if self._scan_refused else self.last_scan)
            self._refresh_cameras()
        self.listener.before_detection(detection, folded)
        result = None
        if folded:
            if not detection.detected:
                self.negative_updates += 1
                if not self.evidence.occlusion and detection.foreground is not None:
                    detection = CameraDetection(
                        detection.camera_id, detection.stamp, detection.arrival_stamp, None, detection.confidence, None
                    )
            else:
                self.positive_updates += 1
            result = self.filter.update_detection(detection)
        if health is not None:
            health.after_update(detection, result)
        self.listener.on_detection(detection, result)


def receive_batch(robots: Sequence[RobotRuntime], messages: Sequence[Sequence[object]]) -> None:
    """:meth:`RobotRuntime.receive` of each robot with its messages, the filters' work over the
    particles batched (:mod:`filters.mcl.batch`). The usual tick — an odometry increment, then
    at most one scan, then camera reports — goes in three passes over the robots (all
    predictions, all scans, then each robot's camera reports in its order); each robot sees its
    own messages in its own order, with its listener called as :meth:`RobotRuntime.receive`
    calls it. A robot whose messages are ordered otherwise receives them by itself."""
    from filters.mcl.batch import predict_batch, update_laser_batch

    usual: list[tuple[RobotRuntime, OdometryIncrement, LaserScan | None, Sequence[object]]] = []
    for robot, batch in zip(robots, messages, strict=True):
        split = _usual_tick(batch)
        if split is None:
            robot.receive(batch)
        else:
            usual.append((robot, *split))
    predict_batch([robot.filter for robot, *_ in usual], [odom for _, odom, _, _ in usual])
    for robot, odom, _, _ in usual:
        robot.last_odometry = odom
        if robot.health is not None:
            robot.health.on_odometry(odom)
        robot.listener.on_odometry(odom)
    scanning = [(robot, scan) for robot, _, scan, _ in usual if scan is not None]
    for robot, scan in scanning:
        robot.last_scan = scan
        robot.recent_scans.append(scan)
    results = update_laser_batch([robot.filter for robot, _ in scanning], [scan for _, scan in scanning])
    for (robot, scan), result in zip(scanning, results, strict=True):
        robot._note_scan(result)
        robot.listener.on_scan(scan, result)
    for robot, _, _, rest in usual:
        if rest:
            robot.receive(rest)


def _usual_tick(messages: Sequence[object]) -> tuple[OdometryIncrement, LaserScan | None, Sequence[object]] | None:
    """(odometry, scan or None, the camera messages after them) of a tick's messages in the usual
    order, or None for any other sequence."""
    if not messages or not isinstance(messages[0], OdometryIncrement):
        return None
    scan = messages[1] if len(messages) > 1 and isinstance(messages[1], LaserScan) else None
    rest = messages[1 if scan is None else 2:]
    if any(isinstance(m, (OdometryIncrement, LaserScan)) for m in rest):
        return None
    return messages[0], scan, rest


@dataclass(frozen=True)
class LogStep:
    """The belief after one message of a replayed log: the message's arrival time, the message,
    the weighted mean pose and the entropy."""

    time: float
    message: object
    mean: NDArray[np.float64]
    entropy: float


def arrival_time(message: object) -> float:
    """When the robot receives a message: camera reports arrive late, the rest at their stamp."""
    if isinstance(message, (CameraDetection, CameraFrame)):
        return float(message.arrival_stamp)
    return float(message.stamp)  # type: ignore[attr-defined]


_ARRIVAL_PRIORITY = {OdometryIncrement: 0, LaserScan: 1, CameraFrame: 2, CameraDetection: 2}


def replay(
    robot: RobotRuntime,
    messages: Iterable[object],
    on_step: Callable[[LogStep], None] | None = None,
    record: bool = True,
) -> list[LogStep]:
    """Replay a log's messages through the robot in arrival order, as it would receive them.

    Messages are sorted stably by arrival time (camera reports by ``arrival_stamp``, so an
    out-of-order log is replayed in order); at equal times odometry comes first, then scans,
    then camera reports (predict before update). ``on_step`` sees the belief after each message;
    with ``record`` the steps are also returned.
    """
    ordered = sorted(messages, key=lambda m: (arrival_time(m), _ARRIVAL_PRIORITY.get(type(m), 3)))
    steps: list[LogStep] = []
    for message in ordered:
        robot.receive((message,))
        if record or on_step is not None:
            step = LogStep(arrival_time(message), message, robot.filter.estimate().mean, robot.filter.entropy())
            if on_step is not None:
                on_step(step)
            if record:
                steps.append(step)
    return steps
