"""The robot's defence against a wrong camera: a consistency test of each report against the
belief, a per-camera quarantine, and online re-calibration of a quarantined camera.

Only while the belief built from the laser and the odometry is concentrated (the particles' RMS
distance from their mean, at the frame's stamp, at most ``MCLConfig.camera_defence_spread``) is a
camera's report judged; a spread belief has no opinion to judge it by.

A positive detection at floor point r is scored by the log Bayes factor of "this camera is
wrong" against "this camera is right". Right: the report is the robot's marker, with the camera's
σ and the belief's spread, or one of its false detections; wrong: the camera hangs elsewhere than
its model says, so the marker lands displaced by an unknown offset of spread
:data:`WRONG_OFFSET_M`, or it is a false detection:

    ℓ = log((1 − ε)·N(r; μ, S + B²) + ε·u) − log((1 − ε)·N(r; μ, S) + ε·u),   S = P + diag σ²,

with μ, P the belief's mean and covariance at the stamp, B = :data:`WRONG_OFFSET_M`, u one over
the camera's visible floor and ε the filter's ``detection_epsilon``. A detection far from the
belief is a false detection under both, and says little about the camera. A detection with
N(r; μ, S) < u (the belief predicts it worse than a uniform report would) is *inconsistent*.
Close to the belief (within :data:`TWIN_DISTANCE_M`) an inconsistent detection is the camera's
fault; farther, the laser is asked first: the latest scan's likelihood at the detected point
(best heading, a few points around it) against the belief's. Unless the belief explains the
scan at least e^:data:`LASER_MARGIN` times better, the belief, not the camera, is in doubt (a
belief concentrated on a twin room), and the report goes to the filter as usual; the same holds
when another camera reported the robot recently at the same wrong place. Otherwise the detection
is gated — neither weighed nor used for a sensor reset — and counted.

A "not seen" frame while at least :data:`WELL_INSIDE_SHARE` of the belief lies in the camera's
calibrated view (and the marker there is not occluded) scores ℓ = log(:data:`MISS_IF_WRONG` /
(1 − P_D)): a moved camera stops seeing the robot where its model says it should. Misses alone
raise the evidence to half the threshold at most: a belief wrongly concentrated inside a view
makes a correct camera miss too, and the filter's negative reset must get to act on it. But the
misses of a camera already under suspicion (evidence above :data:`SUSPICION_NATS`) are gated:
a moved camera's misses would otherwise start that negative reset and hand the belief to a twin.

The evidence is a CUSUM per camera, S ← max(0, S·e^(−Δt/τ) + ℓ), fading with
τ = :data:`EVIDENCE_MEMORY_S` between reports; when S exceeds
``MCLConfig.camera_defence_threshold`` (nats: the odds of "wrong" over "right" from the reports
since S was last zero) the camera is quarantined: none of its reports is folded in. Once the
belief is concentrated again, each detection of a quarantined camera gives a pair (the robot's
estimated position at the frame's stamp, the marker pixel) to a
:class:`~filters.calibration.self_calibration.PairCollector` with the self-calibration's rules;
with ``camera_defence_pairs`` of them the camera is re-calibrated (Tsai, marker plane, σ from the
pairs' residuals), the new model swapped into the filter and the camera re-admitted.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from filters.calibration.self_calibration import (
    PairCollector,
    PoseSynchroniser,
    data_sheet_constants,
    fit_detection_model,
)
from filters.calibration.tsai import CalibrationInputError
from filters.cameras import CalibratedCamera
from filters.mcl.camera_interface import CameraModel
from filters.mcl.detection import marker_occluded
from filters.mcl.filter import CoopMCL, UpdateResult
from filters.messages import CameraDetection, LaserScan, OdometryIncrement

log = logging.getLogger(__name__)

#: The belief must explain the latest scan this many nats better than the best pose at a
#: detection before the detection, not the belief, is blamed (tempered scan likelihoods).
LASER_MARGIN = 3.0
#: Spread (m) of the displacement of a wrong (moved) camera's reports of the robot.
WRONG_OFFSET_M = 0.5
#: An inconsistent detection farther (m) than this from the belief's mean may mean a wrong belief
#: (a twin place): the laser and the other cameras are asked before the camera is blamed.
TWIN_DISTANCE_M = 1.0
#: Headings tried at each point around a detection in the laser test.
LASER_HEADINGS = 36
#: Share of the belief that must lie in a camera's calibrated view for a miss to count.
WELL_INSIDE_SHARE = 0.95
#: P("not seen" | the camera is wrong, the robot inside its calibrated view).
MISS_IF_WRONG = 0.5
#: Evidence (nats) above which a camera's "not seen" inside its view is gated as well: its
#: misses would start the filter's negative reset on the word of a camera in doubt.
SUSPICION_NATS = 1.0
#: Another camera's inconsistent detection within this many seconds and this far (m, beyond
#: three combined σ) from one now says the belief, not the cameras, is wrong.
AGREEMENT_WINDOW_S = 2.0
AGREEMENT_SLACK_M = 0.3
#: Time constant (s) with which a camera's evidence fades: the simulator's and a real detector's
#: occasional false detections, each worth up to log(1/ε), must not add up over an hour.
EVIDENCE_MEMORY_S = 10.0
#: Seconds of odometry the re-calibration's synchroniser keeps.
SYNC_DURATION_S = 2.0


@dataclass
class CameraRecord:
    """What the defence knows of one camera: its evidence (nats), whether it is quarantined, the
    reports it gated, judged and how often it re-calibrated the camera."""

    evidence: float = 0.0
    evidence_stamp: float = -math.inf
    quarantined: bool = False
    gated: int = 0
    judged: int = 0
    quarantines: int = 0
    recalibrations: int = 0
    quarantined_at: float | None = None
    collector: PairCollector | None = None
    last_disagreement: tuple[float, NDArray[np.float64]] | None = field(default=None, repr=False)

    def faded(self, stamp: float) -> float:
        """The evidence faded to ``stamp`` (which becomes the evidence's stamp)."""
        elapsed = stamp - self.evidence_stamp
        if elapsed > 0.0:
            self.evidence *= math.exp(-elapsed / EVIDENCE_MEMORY_S) if math.isfinite(elapsed) else 0.0
            self.evidence_stamp = stamp
        return self.evidence


@dataclass(frozen=True)
class _Belief:
    """The belief at a frame's stamp as a Gaussian: mean (2,), covariance (2, 2), RMS spread."""

    xy: NDArray[np.float64]
    mean: NDArray[np.float64]
    cov: NDArray[np.float64]
    spread: float


class CameraHealth:
    """The consistency test, quarantine and re-calibration of the robot's cameras (see the module
    docstring); owned by :class:`filters.runtime.RobotRuntime` when ``MCLConfig.camera_defence``."""

    def __init__(self, mcl: CoopMCL) -> None:
        self.filter = mcl
        self.config = mcl.config
        #: The models the robot was built with: each run starts from them again.
        self.original_models: dict[str, CameraModel] = dict(mcl.cameras)
        self.sync = PoseSynchroniser(SYNC_DURATION_S)
        self.records: dict[str, CameraRecord] = {}
        #: Bumped whenever a model is swapped in the filter: the runtime refreshes its snapshot.
        self.models_version = 0
        self._pending_miss: tuple[str, float] | None = None

    def clear(self) -> None:
        """A new run: no evidence, no quarantine, the original models back in the filter."""
        if any(self.filter.cameras.get(cid) is not model for cid, model in self.original_models.items()):
            for model in self.original_models.values():
                self.filter.add_camera(model)
            self.models_version += 1
        self.records = {cid: CameraRecord() for cid in self.original_models}
        self.sync.clear()
        self._pending_miss = None

    # ------------------------------------------------------------------ state
    @property
    def quarantined(self) -> list[str]:
        """The cameras quarantined now, sorted."""
        return sorted(cid for cid, r in self.records.items() if r.quarantined)

    @property
    def gated(self) -> dict[str, int]:
        """Detections gated since the run began, by camera (cameras that gated none left out)."""
        return {cid: r.gated for cid, r in sorted(self.records.items()) if r.gated}

    @property
    def recalibrated(self) -> dict[str, int]:
        """Re-calibrations since the run began, by camera (cameras never re-calibrated left out)."""
        return {cid: r.recalibrations for cid, r in sorted(self.records.items()) if r.recalibrations}

    def summary(self) -> dict[str, object]:
        """The defence's state for an env's ``info``."""
        return {"quarantined_cameras": self.quarantined, "gated_detections": self.gated,
                "recalibrated_cameras": self.recalibrated}

    # ------------------------------------------------------------------ the runtime's hooks
    def on_odometry(self, increment: OdometryIncrement) -> None:
        self.sync.add_odometry(increment)

    def admit(self, detection: CameraDetection, scan: LaserScan | None) -> bool:
        """Whether the runtime should fold ``detection`` (of a camera the filter has a model of)
        in; a report of a quarantined camera may feed its re-calibration instead."""
        cid = detection.camera_id
        record = self.records.setdefault(cid, CameraRecord())
        self._pending_miss = None
        if record.quarantined:
            if detection.detected:
                self._collect(cid, record, detection)
            return False
        belief = self._belief_at(float(detection.stamp))
        if belief is None:
            return True
        camera = self.filter.cameras[cid]
        if not detection.detected:
            miss = self._miss_evidence(camera, detection, belief)
            if miss is None:
                return True
            if record.faded(float(detection.stamp)) > SUSPICION_NATS:
                record.gated += 1  # a camera under suspicion loses its "not seen" first
                return False
            self._pending_miss = (cid, miss)
            return True
        where = np.asarray(camera.pixel_to_world(np.asarray(detection.marker_pixel, dtype=np.float64)))
        where = where.reshape(-1)
        if where.shape != (2,) or not np.all(np.isfinite(where)):
            return True
        record.judged += 1
        evidence, consistent, sigma = self._detection_evidence(camera, where, belief)
        if consistent:
            self._add(cid, record, evidence, float(detection.stamp))
            return True
        far = math.hypot(*(where - belief.mean)) > TWIN_DISTANCE_M
        if far and (self._others_agree(cid, where, float(detection.stamp), sigma)
                    or not self._laser_confirms(scan, where, float(detection.stamp), sigma)):
            log.debug("camera %r: detection at %s inconsistent with the belief at %s, which the laser does not "
                      "confirm; used", cid, np.round(where, 2).tolist(), np.round(belief.mean, 2).tolist())
            return True  # the belief is in doubt, not the camera
        record.gated += 1
        record.last_disagreement = (float(detection.stamp), self.filter.carried_to_now(
            np.array([[where[0], where[1], 0.0]]), float(detection.stamp))[0, :2])
        log.debug("camera %r: detection at %s inconsistent with the belief at %s; not used",
                  cid, np.round(where, 2).tolist(), np.round(belief.mean, 2).tolist())
        self._add(cid, record, evidence, float(detection.stamp))
        return False

    def after_update(self, detection: CameraDetection, result: UpdateResult | None) -> None:
        """After the runtime folded ``detection`` in (``result`` None: it did not): a miss the
        filter used counts as evidence."""
        pending, self._pending_miss = self._pending_miss, None
        if pending is None or result is None or result.affected == 0 or pending[0] != detection.camera_id:
            return
        cid, miss = pending
        record = self.records[cid]
        faded = record.faded(float(detection.stamp))
        ceiling = 0.5 * self.config.camera_defence_threshold
        record.evidence = max(faded, min(faded + miss, ceiling))

    # ------------------------------------------------------------------ scoring
    def _belief_at(self, stamp: float) -> _Belief | None:
        """The belief at ``stamp`` as a Gaussian, or None when it is not concentrated."""
        xy = self.filter.positions_at(stamp)
        w = self.filter.weights
        mean = w @ xy
        d = xy - mean
        cov = (d * w[:, None]).T @ d
        spread = math.sqrt(max(float(cov[0, 0] + cov[1, 1]), 0.0))
        if not spread <= self.config.camera_defence_spread:
            return None
        return _Belief(xy, mean, cov, spread)

    def _uniform_density(self, camera: CameraModel) -> float:
        area = getattr(camera, "visible_floor_area", None)
        if area is None or not area > 0:
            grid = self.filter.grid
            area = float(np.count_nonzero(grid.free)) * grid.resolution**2
        return 1.0 / float(area)

    def _detection_evidence(
        self, camera: CameraModel, where: NDArray[np.float64], belief: _Belief
    ) -> tuple[float, bool, NDArray[np.float64]]:
        """(ℓ, whether the detection is consistent, S) of a detection at ``where``."""
        floor = self.config.detection_sigma_floor
        sx, sy = (max(float(s), floor) for s in camera.detection_sigma)
        combined = belief.cov + np.diag([sx * sx, sy * sy])
        d = where - belief.mean
        log_u = math.log(self._uniform_density(camera))
        log_eps_u = math.log(self.config.detection_epsilon) + log_u
        log_keep = math.log1p(-self.config.detection_epsilon)
        log_right = _log_gauss(d, combined)
        log_wrong = _log_gauss(d, combined + WRONG_OFFSET_M**2 * np.eye(2))
        evidence = float(np.logaddexp(log_keep + log_wrong, log_eps_u) - np.logaddexp(log_keep + log_right, log_eps_u))
        return evidence, log_right >= log_u, combined

    def _miss_evidence(self, camera: CameraModel, detection: CameraDetection, belief: _Belief) -> float | None:
        """ℓ of a "not seen" frame, or None when the belief is not well inside the camera's view
        (or the marker there would be occluded)."""
        seen = np.asarray(camera.sees(belief.xy), dtype=bool)
        if float(self.filter.weights @ seen) < WELL_INSIDE_SHARE:
            return None
        if detection.foreground is not None:
            mask = detection.foreground_mask()
            if mask is not None and bool(marker_occluded(belief.mean[None], camera, np.asarray(mask, bool))[0]):
                return None
        p_detect = min(float(camera.detection_probability), self.config.max_detection_probability)
        return math.log(MISS_IF_WRONG) - math.log1p(-p_detect)

    def _laser_confirms(
        self, scan: LaserScan | None, where: NDArray[np.float64], stamp: float, combined: NDArray[np.float64]
    ) -> bool:
        """Whether the latest scan says the belief is right and a robot at ``where`` is not: the
        belief explains it at least e^LASER_MARGIN better than the best heading at the detected
        point or one combined σ around it."""
        if scan is None:
            return False
        sx, sy = math.sqrt(combined[0, 0]), math.sqrt(combined[1, 1])
        points = where + np.array([[0.0, 0.0], [sx, 0.0], [-sx, 0.0], [0.0, sy], [0.0, -sy]])
        headings = np.linspace(-math.pi, math.pi, LASER_HEADINGS, endpoint=False)
        then = np.column_stack([np.repeat(points, headings.size, axis=0), np.tile(headings, points.shape[0])])
        candidates = self.filter.carried_to_now(then, stamp)
        best = float(np.max(self.filter.scan_log_likelihood(candidates, scan)))
        particles = self.filter.scan_log_likelihood(self.filter.poses, scan)
        w = self.filter.weights
        top = float(np.max(particles))
        if not math.isfinite(top):
            return False
        belief = top + math.log(float(w @ np.exp(particles - top)))
        return belief - best >= LASER_MARGIN

    def _others_agree(self, cid: str, where: NDArray[np.float64], stamp: float, combined: NDArray[np.float64]) -> bool:
        """Whether another camera's recent inconsistent detection put the robot where this one does."""
        reach = 3.0 * math.sqrt(float(np.max(np.diag(combined)))) + AGREEMENT_SLACK_M
        now = self.filter.carried_to_now(np.array([[where[0], where[1], 0.0]]), stamp)[0, :2]
        for other, record in self.records.items():
            if other == cid or record.last_disagreement is None:
                continue
            then, xy = record.last_disagreement
            if stamp - then <= AGREEMENT_WINDOW_S and math.hypot(*(xy - now)) <= reach:
                return True
        return False

    def _add(self, cid: str, record: CameraRecord, evidence: float, stamp: float) -> None:
        record.evidence = max(0.0, record.faded(stamp) + evidence)
        if record.evidence > self.config.camera_defence_threshold:
            record.quarantined = True
            record.quarantines += 1
            record.quarantined_at = stamp
            record.evidence = 0.0
            camera = self.filter.cameras[cid]
            if isinstance(camera, CalibratedCamera) and self.config.camera_defence_pairs > 0:
                record.collector = PairCollector(camera.image_size, target=self.config.camera_defence_pairs)
            log.warning("camera %r quarantined at %.1f s: its reports disagree with the belief", cid, stamp)

    # ------------------------------------------------------------------ re-calibration
    def _collect(self, cid: str, record: CameraRecord, detection: CameraDetection) -> None:
        """A quarantined camera's detection as a calibration pair, while the belief is concentrated."""
        collector = record.collector
        if collector is None or self.sync.latest_stamp is None:
            return
        if self._belief_at(float(detection.stamp)) is None:
            return
        estimate = self.filter.estimate().mean
        pose_then = self.sync.pose_at(float(detection.stamp), estimate)
        collector.offer(pose_then[:2], detection.marker_pixel, float(detection.stamp))
        if collector.full:
            self._recalibrate(cid, record, collector)

    def _recalibrate(self, cid: str, record: CameraRecord, collector: PairCollector) -> None:
        """Calibrate a quarantined camera from its pairs, swap the model in and re-admit it; pairs
        that cannot calibrate (on a line, inconsistent) are dropped and collection starts again."""
        old = self.filter.cameras[cid]
        assert isinstance(old, CalibratedCamera)
        try:
            calibration = collector.calibrate(data_sheet_constants(old.camera.intrinsics))
            model = CalibratedCamera(cid, calibration, self.filter.grid, old.marker_height, (1.0, 1.0),
                                     old.detection_probability, false_detection_rate=old.false_detection_rate,
                                     n_pairs=collector.n, provenance={**old.provenance, "recalibrated_online": True})
            keep = np.ones(collector.n, dtype=bool)
            keep[list(collector.rejected)] = False
            back = model.pixel_to_world(collector.pixels[keep])
            sigma = fit_detection_model(back, collector.world[keep])
        except (CalibrationInputError, ValueError) as err:
            log.info("camera %r: online re-calibration refused (%s); collecting again", cid, err)
            record.collector = PairCollector(old.image_size, target=collector.target)
            return
        self.filter.add_camera(model.with_detection_model(sigma, old.detection_probability))
        self.models_version += 1
        record.quarantined = False
        record.collector = None
        record.recalibrations += 1
        record.evidence = 0.0
        log.warning("camera %r re-calibrated online from %d pairs and re-admitted", cid, collector.n)


def defence_for(mcl: CoopMCL) -> CameraHealth | None:
    """The runtime's camera defence: a :class:`CameraHealth` when the filter's config asks for it."""
    return CameraHealth(mcl) if mcl.config.camera_defence else None


def _log_gauss(d: NDArray[np.float64], cov: NDArray[np.float64]) -> float:
    """log N(d; 0, cov) of a 2-D offset."""
    det = float(cov[0, 0] * cov[1, 1] - cov[0, 1] * cov[1, 0])
    return -0.5 * float(d @ np.linalg.solve(cov, d)) - math.log(2.0 * math.pi * math.sqrt(det))
