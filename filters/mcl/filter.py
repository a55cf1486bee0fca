"""Cooperative Monte Carlo Localization: the paper's Table 1 as a class.

    reset_global(rng) / reset_tracking(pose, cov, rng)       initialise the belief
    forever:
        predict(odometry)                                    motion model
        update_laser(scan)                                   laser perception model
        update_detection(detection)  (detected)              positive detection model
        update_detection(detection)  (not detected)          negative detection model T(r̄ | L, v, obs)

Each update multiplies the (log-)weights by its likelihood and normalises; after it, the set is
resampled when the effective sample size drops below ``resample_threshold``·N (low-variance, or
KLD-sampling), and — augmented MCL — some resampled particles are replaced when the laser
likelihood's short-term average falls below its long-term one: by poses a search over the whole
map finds to explain the scans better than the belief does (``recovery_proposal="scan"``, the
default), or by uniform free-space poses. Beams on small foreground blobs (likely people) are
left out of every scan's weighing (:mod:`filters.mcl.foreground`); a scan with no usable beam at
all (a blacked-out laser) is refused, and the belief moves with the odometry alone until the laser
reports again (``MCLConfig.scan_health``). If an update
leaves every particle with zero weight, the belief is re-initialised over the free space: the
update's :class:`UpdateResult` says ``recovered=True`` and a warning is logged.

The filter sees only messages and the robot's own models (map, calibrated camera models); every
random draw comes from the Generator handed to ``reset_*``, so a seed reproduces a run bit for bit.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.geometry import all_finite, compose, wrap_angle
from filters.maps import OccupancyGrid
from filters.mcl.beam_model import ExpectedRanges
from filters.mcl.camera_interface import CameraModel
from filters.mcl.config import MCLConfig
from filters.mcl.detection import negative_detection_model, positive_detection_model
from filters.mcl.estimates import (
    ClusterEstimate,
    belief_entropy,
    belief_raster,
    cluster_estimate,
    effective_sample_size,
    sample_error,
    weighted_covariance,
    weighted_mean,
)
from filters.mcl.foreground import foreground_blobs
from filters.mcl.laser_models import LaserModel, laser_model_from_config
from filters.mcl.motion import motion_parameters, move_particles, sample_motion_model_odometry
from filters.mcl.particles import (
    adaptive_tempering,
    gaussian_around,
    normalize_log_weights,
    uniform_free_space,
    uniform_log_weights,
    weights_and_ess,
)
from filters.mcl.resampling import augmented_mcl, injection_probability, kld_sampling, low_variance_sampler
from filters.mcl.synchronisation import OdometryHistory, carried_by
from filters.messages import CameraDetection, LaserScan, OdometryIncrement

log = logging.getLogger(__name__)

POOL_IDLE_UPDATES = 20
"""Scans without an injection request after which the scan-proposal recovery forgets its
search (:meth:`CoopMCL._search`): a brief lull in a recovery keeps what the search found."""

@dataclass(frozen=True)
class UpdateResult:
    """What one measurement update did.

    ``log_likelihood``: log of the measurement's average likelihood under the prior belief,
    log Σ_i w_i·p(z | x_i) (−inf when it annihilated the belief); ``ess`` the effective sample
    size after weighting; ``resampled``; ``injected``: particles augmented MCL put in at this
    update, weighed by it with the rest (asked for by the previous resampling); ``recovered``:
    the weights were all zero and the belief was re-initialised; ``n_particles`` after the
    update; ``affected``: particles whose weight the update changed (for a negative detection:
    those in the camera's unoccluded view); ``refused``: the measurement carried no information
    and was not used (a laser scan without a single usable beam, see :meth:`CoopMCL.begin_laser`).
    """

    log_likelihood: float
    ess: float
    resampled: bool
    injected: int
    recovered: bool
    n_particles: int
    affected: int
    refused: bool = False


@dataclass(frozen=True)
class LaserWork:
    """A laser update between :meth:`CoopMCL.begin_laser` and :meth:`CoopMCL.finish_laser`: the
    ranges ``z`` and robot-frame ``angles`` of the beams weighed, the scan's ``range_max``, and
    the particles the uniform recovery proposal ``injected`` at its start."""

    z: NDArray[np.float64]
    angles: NDArray[np.float64]
    range_max: float
    injected: int


@dataclass(frozen=True)
class PoseEstimate:
    """Weighted mean pose (circular mean heading) and (3, 3) covariance."""

    mean: NDArray[np.float64]
    cov: NDArray[np.float64]


class CoopMCL:
    """The robot's belief over (x, y, θ), updated by odometry, laser and camera detections.

    Args:
        grid: the map the robot knows.
        config: :class:`MCLConfig` (default: the paper's 400 particles, beam model, 60 beams).
        cameras: the robot's calibrated camera models (see :class:`CameraModel`), by ``camera_id``.
        expected_ranges: the expected-range backend of a laser model that reads one (the beam
            model); default: a :class:`~filters.raycast.RangeTable` for the map, built (and cached)
            on the first scan for that scan's ``range_max``.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        config: MCLConfig | None = None,
        cameras: Iterable[CameraModel] | Mapping[str, CameraModel] = (),
        expected_ranges: ExpectedRanges | None = None,
    ) -> None:
        self.grid = grid
        self.config = MCLConfig() if config is None else config
        if not isinstance(self.config, MCLConfig):
            raise ValueError(f"config must be an MCLConfig, got {type(self.config).__name__}")
        self._cameras: dict[str, CameraModel] = {}
        for camera in (cameras.values() if isinstance(cameras, Mapping) else cameras):
            self.add_camera(camera)
        self._laser: LaserModel = laser_model_from_config(self.config, grid, expected_ranges)
        self._free_area = float(np.count_nonzero(grid.free)) * grid.resolution**2
        if self._free_area <= 0.0:
            raise ValueError(f"map {grid.name!r} has no free cell")
        self._scan_beams = self.config.scan_beams
        self._beam_index: dict[int, NDArray[np.intp]] = {}
        self._history = OdometryHistory(self.config.odometry_history)
        self._rng: np.random.Generator | None = None
        self._poses = np.zeros((0, 3))
        self._logw = np.zeros(0)
        self._weights_cache: tuple[NDArray[np.float64], NDArray[np.float64], float] | None = None
        self._unchanged: tuple[NDArray[np.float64], UpdateResult] | None = None
        self._log_w_slow = -math.inf
        self._log_w_fast = -math.inf
        self._pending_injection = 0.0
        self._pool = np.zeros((0, 3))  # scan-proposal recovery: the search's hypotheses (see _search)
        self._pool_idle = 0
        self._doubts: list[_CameraDoubt] = []  # "not seen" reports the belief was sure to be seen in
        self._at_stamp: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None = None
        self._blackout: _ScanBlackout | None = None

    # ------------------------------------------------------------------ cameras
    def add_camera(self, camera: CameraModel) -> None:
        """Register (or replace) the robot's model of a camera."""
        if not isinstance(camera, CameraModel):
            raise ValueError(f"camera model {camera!r} does not implement filters.mcl.camera_interface.CameraModel")
        self._cameras[str(camera.camera_id)] = camera

    @property
    def cameras(self) -> Mapping[str, CameraModel]:
        return dict(self._cameras)

    # ------------------------------------------------------------------ initialisation
    def reset_global(self, rng: np.random.Generator) -> None:
        """Global localization: particles uniform over free space and heading — and, with
        ``MCLConfig.global_init_candidates``, redrawn at the first scan from that many uniform
        candidates in proportion to the scan's likelihood (see :meth:`_initialise_from_scan`)."""
        self._start(rng)
        n = self.config.kld_max_particles if self.config.kld_sampling else self.config.n_particles
        self._set(uniform_free_space(self.grid, self._rng, n, self.config.init_clearance))
        self._initialise_at_first_scan = self.config.global_init_candidates > 0

    def reset_tracking(self, pose: ArrayLike, cov: ArrayLike, rng: np.random.Generator) -> None:
        """Position tracking: particles from N(pose, cov) (cov (3, 3) or (3,) variances)."""
        self._start(rng)
        n = self.config.n_particles
        if self.config.kld_sampling:
            n = min(max(n, self.config.kld_min_particles), self.config.kld_max_particles)
        self._set(gaussian_around(pose, cov, self._rng, n))

    def _start(self, rng: np.random.Generator) -> None:
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self._rng = rng
        self._history.clear()
        self._log_w_slow = self._log_w_fast = -math.inf
        self._pending_injection = 0.0
        self._pool = np.zeros((0, 3))
        self._pool_idle = 0
        self._doubts = []
        self._initialise_at_first_scan = False
        # the (chained) odometry pose when each gated source's last report was used; None: before
        # the first odometry
        self._odometry_at_use: dict[str, NDArray[np.float64] | None] = {}
        self._at_stamp = None
        self._blackout = None

    def _set(self, poses: NDArray[np.float64]) -> None:
        self._poses = np.ascontiguousarray(poses, dtype=np.float64)
        self._logw = uniform_log_weights(poses.shape[0])

    def _require_reset(self) -> np.random.Generator:
        if self._rng is None:
            raise RuntimeError("CoopMCL: call reset_global(rng) or reset_tracking(pose, cov, rng) first")
        return self._rng

    # ------------------------------------------------------------------ state
    @property
    def poses(self) -> NDArray[np.float64]:
        """(N, 3) particle poses (a read-only view)."""
        view = self._poses.view()
        view.flags.writeable = False
        return view

    @property
    def log_weights(self) -> NDArray[np.float64]:
        """(N,) normalised log-weights (a read-only view)."""
        view = self._logw.view()
        view.flags.writeable = False
        return view

    @property
    def weights(self) -> NDArray[np.float64]:
        """(N,) normalised weights (read-only)."""
        return self._weights_and_ess()[0]

    def _weights_and_ess(self) -> tuple[NDArray[np.float64], float]:
        """The weights and N_eff of the current log-weights, computed once per weight state: the
        env, the policies and the no-change updates read them several times a tick. Every change
        of the weights assigns a new ``_logw`` array, which is what the cache is keyed on."""
        cached = self._weights_cache
        if cached is None or cached[0] is not self._logw:
            w = np.exp(self._logw)
            w.flags.writeable = False
            cached = self._weights_cache = (self._logw, w, effective_sample_size(w) if w.size else 0.0)
        return cached[1], cached[2]

    @property
    def n_particles(self) -> int:
        return int(self._poses.shape[0])

    @property
    def odometry_span(self) -> tuple[float, float] | None:
        """(oldest, newest) stamp of the odometry the filter keeps to place late camera reports in
        time (``MCLConfig.odometry_history`` seconds); None before the first increment."""
        first, last = self._history.earliest_stamp, self._history.latest_stamp
        return None if first is None or last is None else (first, last)

    @property
    def laser_model(self) -> LaserModel:
        """The laser model every scan is weighed with (built once from ``config.laser_model``)."""
        return self._laser

    # ------------------------------------------------------------------ motion
    def predict(self, odom: OdometryIncrement) -> None:
        """Move the particles by an odometry increment (sample_motion_model_odometry)."""
        motion, noise = self.begin_predict(odom)
        self._poses = move_particles(self._poses, motion, noise)

    def begin_predict(
        self, odom: OdometryIncrement, noise_out: NDArray[np.float64] | None = None
    ) -> tuple[tuple[float, float, float, float, float, float], NDArray[np.float64]]:
        """Everything of :meth:`predict` but moving the particles: check the increment, draw the
        particles' noise (into ``noise_out``, (N, 3), if given), move the recovery's pool, note
        the odometry. Returns the motion (:func:`motion_parameters`) and the noise, for the
        caller to move the particles with (:func:`move_particles`, or many filters' at once);
        the draws are made in :meth:`predict`'s order."""
        rng = self._require_reset()
        before = np.asarray(odom.pose_before, dtype=np.float64)
        after = np.asarray(odom.pose, dtype=np.float64)
        for name, value in (("pose_before", before), ("pose", after)):
            if value.shape != (3,) or not all_finite(value):
                raise ValueError(f"OdometryIncrement.{name} must be a finite (x, y, theta), got {value!r}")
        for name in ("stamp_before", "stamp"):
            if not math.isfinite(float(getattr(odom, name))):
                raise ValueError(f"OdometryIncrement.{name} must be finite, got {getattr(odom, name)!r}")
        c = self.config
        alphas = (c.alpha1, c.alpha2, c.alpha3, c.alpha4)
        motion = motion_parameters(before, after, alphas)
        if noise_out is None:
            noise = rng.standard_normal((self._poses.shape[0], 3))
        else:
            noise = rng.standard_normal(out=noise_out)
        if self._pool.shape[0]:
            self._pool = sample_motion_model_odometry(self._pool, before, after, alphas, rng)
        first = self._history.latest_pose is None
        self._history.add(float(odom.stamp_before), before, float(odom.stamp), after)
        if first:  # reports used before the first odometry were used where it starts
            start = self._history.pose_at(float(odom.stamp_before))
            self._odometry_at_use = dict.fromkeys(self._odometry_at_use, start)
        return motion, noise

    def set_moved_poses(self, poses: NDArray[np.float64]) -> None:
        """Take ``poses`` (N, 3), C-contiguous float64, not written to afterwards) as the particles
        moved by the motion :meth:`begin_predict` returned: the end of a prediction made by the
        caller."""
        if poses.shape != self._poses.shape:
            raise ValueError(f"moved poses have shape {poses.shape}, the particles {self._poses.shape}")
        self._poses = poses

    def _too_little_motion(self, source: str) -> bool:
        """amcl's ``update_min_d``/``update_min_a`` gate for one source of reports (the laser, or
        one camera's negative reports): True while the odometry has neither moved
        ``update_min_distance`` nor turned ``update_min_angle`` since that source's last report
        used — reports taken from (almost) the same pose are not independent evidence, and
        folding in each one would make the belief ever more certain of whatever the first one
        said. Otherwise the report is let through and the source's reference pose moves here."""
        c = self.config
        now = self._history.latest_pose
        if source in self._odometry_at_use:
            then = self._odometry_at_use[source]
            moved = turned = 0.0  # no odometry yet: not moved since
            if now is not None:
                moved = math.hypot(now[0] - then[0], now[1] - then[1])
                turned = abs(wrap_angle(float(now[2] - then[2])))
            if moved < c.update_min_distance and turned < c.update_min_angle:
                return True
        self._odometry_at_use[source] = now
        return False

    # ------------------------------------------------------------------ laser
    def update_laser(self, scan: LaserScan) -> UpdateResult:
        """Weight the particles by the scan (the config's laser model, subsampled beams)."""
        work = self.begin_laser(scan)
        if isinstance(work, UpdateResult):
            return work
        return self.finish_laser(work, self._scan_log_likelihood(self._poses, work.z, work.angles, work.range_max))

    def begin_laser(self, scan: LaserScan) -> UpdateResult | LaserWork:
        """The part of :meth:`update_laser` before the particles' scan likelihood: the update's
        result when it ends there (refused, gated, or the first scan of a global localization),
        else the beams to weigh the particles with (:class:`LaserWork`), for :meth:`finish_laser`
        with their log-likelihoods (of this filter's laser model, by the caller: many filters'
        at once).

        With ``MCLConfig.scan_health`` a scan without a single usable beam is refused before
        anything else sees it (``UpdateResult.refused``): weighed, an all-maximum-range scan
        favours the poses that look into open space, an all-zero one the poses against a wall,
        and the recovery's search finds such poses that explain the scan far better than the
        true one and hands them the belief. The motion gate, a pending injection and a global
        localization's first-scan start wait for the next usable scan."""
        self._require_reset()
        ranges, range_max = self._check_scan(scan)
        c = self.config
        if c.scan_health:
            blank = _blank_scan_reason(ranges, range_max, c.laser_range_min)
            if blank is not None:
                return self._refuse_scan(float(scan.stamp), blank)
            if self._blackout is not None:
                self._end_blackout(float(scan.stamp))
        if self._too_little_motion("laser"):
            return self._no_change()
        z, angles = self._beams_used(scan, ranges, range_max)
        if self._initialise_at_first_scan:
            return self._initialise_from_scan(self._scan_loglik_of(z, angles, range_max))
        injected = 0 if c.recovery_proposal == "scan" else self._inject()
        return LaserWork(z, angles, range_max, injected)

    def finish_laser(self, work: LaserWork, loglik: NDArray[np.float64]) -> UpdateResult:
        """The rest of :meth:`update_laser`, given the particles' log-likelihoods of the scan."""
        c = self.config
        injected = work.injected
        if c.recovery_proposal == "scan":
            injected, loglik = self._inject_from_scan(self._scan_loglik_of(work.z, work.angles, work.range_max), loglik)
        min_ess = self.config.laser_min_ess_fraction * self.n_particles
        if min_ess > 0.0:
            loglik = adaptive_tempering(self._logw, loglik, min_ess) * loglik
        return self._weigh(loglik, "laser scan", feeds_recovery=True, injected=injected)

    def _refuse_scan(self, stamp: float, reason: str) -> UpdateResult:
        """A scan with no range information: counted, said in the log when a run of them starts,
        and not used."""
        blackout = self._blackout
        if blackout is None:
            log.warning("CoopMCL: the laser scan at t=%.2f s has %s; scans like it are not weighed, the belief "
                        "follows the odometry alone", stamp, reason)
            blackout = self._blackout = _ScanBlackout(stamp)
        blackout.refused += 1
        return UpdateResult(0.0, self._weights_and_ess()[1], False, 0, False, self.n_particles, 0, refused=True)

    def _end_blackout(self, stamp: float) -> None:
        blackout, self._blackout = self._blackout, None
        if blackout is not None:
            log.info("CoopMCL: the laser reports ranges again at t=%.2f s, after %d refused scan(s) over %.2f s",
                     stamp, blackout.refused, stamp - blackout.since)

    def _scan_loglik_of(
        self, z: NDArray[np.float64], angles: NDArray[np.float64], range_max: float
    ) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
        def scan_loglik(poses: NDArray[np.float64]) -> NDArray[np.float64]:
            return self._scan_log_likelihood(poses, z, angles, range_max)

        return scan_loglik

    def _initialise_from_scan(
        self, scan_loglik: Callable[[NDArray[np.float64]], NDArray[np.float64]]
    ) -> UpdateResult:
        """Global localization's first scan as an importance-sampling start: draw
        ``global_init_candidates`` free poses, weigh them by the scan (tempered, so that the N
        particles drawn are N distinct candidates' worth), and draw the particle set from them.

        Why: N uniform particles over an office sit about a metre and tens of degrees apart, so
        the true pose is rarely among them; the first scan's weighing then keeps a few lucky
        particles elsewhere and the truth is lost before any camera can help. Drawn from many
        candidates, the N particles cover the places that *look like* the robot's surroundings —
        the hypotheses the paper's figures show — and the scan has been used exactly once.
        """
        self._initialise_at_first_scan = False
        c = self.config
        rng = self._rng
        n = self.n_particles
        candidates = uniform_free_space(self.grid, rng, max(c.global_init_candidates, n), c.init_clearance)
        loglik = scan_loglik(candidates)
        flat = np.zeros(candidates.shape[0])
        loglik = adaptive_tempering(flat, loglik, float(n)) * np.where(np.isfinite(loglik), loglik, -np.inf)
        logw, log_avg = normalize_log_weights(loglik)
        if not math.isfinite(log_avg):
            return self._no_change()
        weights, ess = weights_and_ess(logw)
        self._set(candidates[low_variance_sampler(weights, rng, n)])
        return UpdateResult(log_avg - math.log(candidates.shape[0]), ess, True, 0, False, n, n)

    def scan_log_likelihood(self, poses: ArrayLike, scan: LaserScan) -> NDArray[np.float64]:
        """log p(scan | pose) for arbitrary poses (K, 3), weighed as an update would weigh the
        scan (the same beams, the laser model's tempering; −inf for a pose it cannot evaluate).
        Changes nothing: for a caller that asks how well a pose explains the latest scan."""
        ranges, range_max = self._check_scan(scan)
        z, angles = self._beams_used(scan, ranges, range_max)
        poses = np.ascontiguousarray(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
        return _nan_as_impossible(self._scan_log_likelihood(poses, z, angles, range_max))

    def positions_at(self, stamp: float) -> NDArray[np.float64]:
        """The particles' (x, y) at ``stamp`` (N, 2; read-only): carried back by the odometry since."""
        xy = self._positions_at(float(stamp))
        view = xy.view()
        view.flags.writeable = False
        return view

    def carried_to_now(self, poses: ArrayLike, stamp: float) -> NDArray[np.float64]:
        """Poses (K, 3) the robot had at ``stamp`` moved to now by the odometry since then."""
        return compose(np.asarray(poses, dtype=np.float64).reshape(-1, 3), self._history.motion_since(float(stamp)))

    def _scan_log_likelihood(
        self, poses: NDArray[np.float64], z: NDArray[np.float64], angles: NDArray[np.float64], range_max: float
    ) -> NDArray[np.float64]:
        """log p(z | x) of the (subsampled, tempered) scan for each pose, by the config's laser model."""
        return self._laser.log_likelihoods(poses, z, angles, range_max)

    def _replace(self, mask: NDArray[np.bool_], poses: NDArray[np.float64], mass: float) -> None:
        """Put ``poses`` in place of the particles in ``mask``; together they carry ``mass`` of the
        belief, the others keep their relative weights and share the rest."""
        self._poses = self._poses.copy()
        self._poses[mask] = poses
        logw = self._logw.copy()
        kept = ~mask
        log_kept = np.logaddexp.reduce(logw[kept]) if kept.any() else -math.inf
        logw[kept] = logw[kept] - log_kept + math.log1p(-mass) if mass < 1.0 else -math.inf
        logw[mask] = math.log(mass / np.count_nonzero(mask))
        self._logw, _ = normalize_log_weights(logw)

    def _check_scan(self, scan: LaserScan) -> tuple[NDArray[np.float64], float]:
        """The scan's ranges and range_max, or ``ValueError`` naming the field that is wrong."""
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        if ranges.ndim != 1 or ranges.size == 0:
            raise ValueError(f"LaserScan.ranges must be a non-empty 1-D array, got shape {ranges.shape}")
        if self._scan_beams is None:
            self._scan_beams = int(ranges.size)
        if ranges.size != self._scan_beams:
            raise ValueError(
                f"LaserScan.ranges has {ranges.size} beams, but the filter's laser has {self._scan_beams} "
                f"(MCLConfig.scan_beams or the first scan)"
            )
        range_max = float(scan.range_max)
        if not (math.isfinite(range_max) and range_max > 0):
            raise ValueError(f"LaserScan.range_max must be a positive number, got {scan.range_max!r}")
        for name in ("angle_min", "angle_increment", "stamp"):
            if not math.isfinite(float(getattr(scan, name))):
                raise ValueError(f"LaserScan.{name} must be finite, got {getattr(scan, name)!r}")
        if not (ranges >= 0.0).all():  # one pass for the good scan; NaN fails the test too
            bad = np.flatnonzero(np.isnan(ranges))
            if bad.size:
                raise ValueError(f"LaserScan.ranges contains NaN at beam(s) {bad[:10].tolist()}")
            bad = np.flatnonzero(ranges < 0)
            raise ValueError(f"LaserScan.ranges contains negative ranges at beam(s) {bad[:10].tolist()}")
        return ranges, range_max

    def _beams_used(
        self, scan: LaserScan, ranges: NDArray[np.float64], range_max: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The ranges and robot-frame angles of the beams weighed: ``laser_beams`` spread evenly
        over the scan, minus those on a foreground blob."""
        index = self._beam_index.get(ranges.size)
        if index is None:
            count = min(self.config.laser_beams, ranges.size)
            index = np.unique(np.round(np.linspace(0, ranges.size - 1, count)).astype(np.intp))
            self._beam_index[ranges.size] = index
        c = self.config
        if c.foreground_max_width > 0.0:
            # beams on what looks like a person in front of the map are no evidence about the map
            blobs = foreground_blobs(np.minimum(ranges, range_max), float(scan.angle_increment), range_max,
                                     c.foreground_max_width, c.foreground_min_jump)
            index = index[~blobs[index]]
        # +inf is "no return" (REP 117), as is anything beyond range_max.
        z = np.minimum(ranges[index], range_max)
        angles = float(scan.angle_min) + float(scan.angle_increment) * index
        return z, angles

    # ------------------------------------------------------------------ cameras
    def update_detection(self, detection: CameraDetection, camera_model: CameraModel | None = None) -> UpdateResult:
        """Fold in one camera's report for one frame: positive if it saw the robot, negative if not.

        The detection is evaluated at the frame's stamp (particles carried back by the odometry
        since then). ``camera_model`` defaults to the registered model for ``detection.camera_id``.
        """
        self._require_reset()
        camera = self._camera_for(detection, camera_model)
        if not math.isfinite(float(detection.stamp)):
            raise ValueError(f"CameraDetection.stamp must be finite, got {detection.stamp!r}")
        if not detection.detected and self._too_little_motion(f"camera {camera.camera_id}"):
            # "Not seen" from the pose of the last "not seen" says nothing new. A detection is
            # always used: its pixel carries independent noise, and it is rare.
            return self._no_change()
        injected = self._inject()
        xy = self._positions_at(float(detection.stamp))
        if detection.detected:
            pixel = np.asarray(detection.marker_pixel, dtype=np.float64).reshape(-1)
            if pixel.shape != (2,) or not np.isfinite(pixel).all():
                raise ValueError(
                    f"CameraDetection.marker_pixel must be a finite (Xf, Yf), got {detection.marker_pixel!r}"
                )
            where = np.asarray(camera.pixel_to_world(pixel), dtype=np.float64).reshape(-1)
            if where.shape != (2,) or not np.isfinite(where).all():
                log.warning("camera %r: marker pixel %s has no floor position in the calibrated model; ignored",
                            camera.camera_id, pixel.tolist())
                return self._no_change(injected)
            fitted = tuple(float(s) for s in camera.detection_sigma)
            if len(fitted) != 2 or not all(math.isfinite(s) and s > 0 for s in fitted):
                raise ValueError(
                    f"camera {camera.camera_id!r}: detection_sigma must be two positive numbers, got {fitted}"
                )
            floor = self.config.detection_sigma_floor
            sigma = (max(fitted[0], floor), max(fitted[1], floor))
            # Bayes factor of the belief against a uniform one, for this detection
            bayes_factor = self._predictive_density(xy, where, sigma) * self._free_area
            epsilon, uniform_density = self._positive_outlier(camera)
            loglik = positive_detection_model(xy, where, sigma, epsilon, uniform_density)
            result = self._weigh(loglik, f"positive detection by camera {camera.camera_id!r}",
                                 affected=self.n_particles, injected=injected)
            if bayes_factor < self.config.detection_reset_bayes_factor and not result.recovered:
                result = self._reset_from_detection(result, where, sigma, float(detection.stamp))
            return result
        p_detect = float(camera.detection_probability)
        if not (0.0 <= p_detect <= 1.0):
            raise ValueError(f"camera {camera.camera_id!r}: detection_probability must be in [0, 1], got {p_detect}")
        p_detect = min(p_detect, self.config.max_detection_probability)
        deferred = callable(detection.foreground)
        if not deferred:
            foreground = _checked_foreground(detection.foreground, camera)
        if not _sees_any(camera, xy):
            # No particle where the camera looks: nothing to weigh, and no call for a deferred
            # mask (on the real pipeline, a background subtraction of the whole frame).
            return self._no_change(injected)
        if deferred:
            foreground = _checked_foreground(detection.foreground_mask(), camera)
        loglik, affected = negative_detection_model(xy, camera, foreground, p_detect)
        result = self._weigh(loglik, f"negative detection by camera {camera.camera_id!r}",
                             affected=int(np.count_nonzero(affected)), injected=injected)
        c = self.config
        if (c.recovery and c.recovery_proposal == "scan" and c.negative_reset_probability > 0.0
                and not result.recovered and result.log_likelihood < math.log(c.negative_reset_probability)):
            # The belief was sure the camera would see the robot, and it did not: a confidently
            # wrong belief (a twin room inside the view). Normalising forgives it — every
            # particle lost the same share — so ask the scan search for poses the camera agrees
            # with (see _inject_from_scan).
            self._doubts.append(_CameraDoubt(camera, foreground, p_detect, result.log_likelihood))
            self._pending_injection = max(self._pending_injection, c.recovery_max_fraction)
        return result

    def _positive_outlier(self, camera: CameraModel) -> tuple[float, float]:
        """(ε, uniform density 1/m²) of the positive update's outlier part: ``detection_epsilon``
        over the free space, or with ``MCLConfig.positive_outlier`` the camera's fitted
        false-detection rate over its visible floor (see :class:`MCLConfig`)."""
        c = self.config
        if not c.positive_outlier:
            return c.detection_epsilon, 1.0 / self._free_area
        fitted = getattr(camera, "false_detection_rate", None)
        epsilon = c.detection_epsilon if fitted is None else max(float(fitted), c.positive_outlier_min_epsilon)
        area = getattr(camera, "visible_floor_area", None)
        area = self._free_area if area is None or not area > 0 else float(area)
        return min(epsilon, 1.0 - c.positive_outlier_min_epsilon), 1.0 / area

    def _positions_at(self, stamp: float) -> NDArray[np.float64]:
        """The particles' (x, y) at ``stamp`` (:func:`poses_at_stamp`). The cameras' frames of
        one tick share their stamp: the result is kept for the next one as long as neither the
        particles (a new array after every change) nor the odometry delta (ditto) changed."""
        delta = self._history.motion_back_to(stamp)
        cached = self._at_stamp
        if cached is not None and cached[0] is self._poses and cached[1] is delta:
            return cached[2]
        xy = carried_by(self._poses, delta)[:, :2]  # poses_at_stamp, with the delta at hand
        self._at_stamp = (self._poses, delta, xy)
        return xy

    def _predictive_density(
        self, xy: NDArray[np.float64], where: NDArray[np.float64], sigma: tuple[float, float]
    ) -> float:
        """The belief's predictive density of the detected position, Σ wᵢ·N(r; xᵢ, σ²) (1/m²)."""
        ux = (xy[:, 0] - where[0]) / sigma[0]
        uy = (xy[:, 1] - where[1]) / sigma[1]
        gauss = np.exp(-0.5 * (ux * ux + uy * uy)) / (2.0 * math.pi * sigma[0] * sigma[1])
        return float(np.dot(self.weights, gauss))

    def _reset_from_detection(
        self, result: UpdateResult, where: NDArray[np.float64], sigma: tuple[float, float], stamp: float
    ) -> UpdateResult:
        """Sensor resetting: the belief explained the detection no better than a uniform belief
        would — a kidnapped robot, or particles that never got there. Redraw ``detection_reset_fraction``
        of the particles from the detection (position from its Gaussian, on free cells; heading
        uniform, which the laser settles within a few scans), taken at the frame's stamp and
        carried to now by the odometry since, carrying that share of the mass."""
        fraction = self.config.detection_reset_fraction
        k = round(fraction * self.n_particles)
        if k == 0:
            return result
        rng = self._rng
        draws = where + np.asarray(sigma) * rng.standard_normal((4 * k, 2))
        free = ~self.grid.is_blocked(draws)
        draws = draws[free][:k]
        if draws.shape[0] == 0:
            return result
        k = draws.shape[0]
        at_stamp = np.column_stack([draws, rng.uniform(-math.pi, math.pi, k)])
        now = compose(at_stamp, self._history.motion_since(stamp))
        mask = np.zeros(self.n_particles, dtype=bool)
        mask[rng.choice(self.n_particles, size=k, replace=False)] = True
        self._replace(mask, now, k / self.n_particles)
        return UpdateResult(result.log_likelihood, effective_sample_size(self.weights), result.resampled,
                            result.injected + k, False, self.n_particles, result.affected)

    def _camera_for(self, detection: CameraDetection, camera_model: CameraModel | None) -> CameraModel:
        if camera_model is not None:
            if not isinstance(camera_model, CameraModel):
                raise ValueError(f"camera_model {camera_model!r} does not implement CameraModel")
            if str(camera_model.camera_id) != str(detection.camera_id):
                raise ValueError(
                    f"CameraDetection.camera_id {detection.camera_id!r} does not match the camera model's "
                    f"camera_id {camera_model.camera_id!r}"
                )
            return camera_model
        camera = self._cameras.get(str(detection.camera_id))
        if camera is None:
            raise ValueError(
                f"CameraDetection.camera_id {detection.camera_id!r} is not a camera the filter knows "
                f"(known: {sorted(self._cameras)})"
            )
        return camera

    # ------------------------------------------------------------------ weighting, resampling, recovery
    def _weigh(self, loglik: NDArray[np.float64], what: str, feeds_recovery: bool = False,
               affected: int | None = None, injected: int = 0) -> UpdateResult:
        c = self.config
        loglik = _nan_as_impossible(loglik)
        logw, log_avg = normalize_log_weights(self._logw + loglik)
        n_affected = self.n_particles if affected is None else affected
        if not math.isfinite(log_avg):
            log.warning("CoopMCL: the %s gave every particle zero weight; re-initialising over the free space", what)
            self._set(uniform_free_space(self.grid, self._rng, self.n_particles, c.init_clearance))
            self._log_w_slow = self._log_w_fast = -math.inf
            self._pending_injection = 0.0
            return UpdateResult(-math.inf, float(self.n_particles), True, self.n_particles, True,
                                self.n_particles, n_affected)
        self._logw = logw
        if feeds_recovery and c.recovery:
            self._log_w_slow, self._log_w_fast, p_inject = augmented_mcl(
                self._log_w_slow, self._log_w_fast, log_avg, c.alpha_slow, c.alpha_fast
            )
        elif c.recovery:
            p_inject = injection_probability(self._log_w_slow, self._log_w_fast)
        else:
            p_inject = 0.0
        p_inject = min(p_inject, c.recovery_max_fraction)
        weights, ess = weights_and_ess(logw)
        resampled = ess < c.resample_threshold * self.n_particles or (feeds_recovery and p_inject > 0.0)
        if resampled:
            self._resample(weights, p_inject)
        return UpdateResult(log_avg, ess, resampled, injected, False, self.n_particles, n_affected)

    def _resample(self, weights: NDArray[np.float64], p_inject: float) -> None:
        c = self.config
        rng = self._rng
        if c.kld_sampling:
            index = kld_sampling(self._poses, weights, rng, c.kld_min_particles, c.kld_max_particles,
                                 c.kld_epsilon, c.kld_delta, c.kld_bin_xy, c.kld_bin_theta)
        else:
            index = low_variance_sampler(weights, rng, c.n_particles)
        self._set(self._poses[index])
        self._pending_injection = p_inject

    def _inject(self) -> int:
        """Augmented MCL's new particles from the uniform proposal (Thrun's Table 8.3), drawn for
        the resampling that asked for them.

        Deferred from the resampling to the start of the next measurement update (the weights
        are still uniform then), so that the new particles are weighed by a measurement before
        any estimate, entropy or raster sees them — Thrun's Table 8.3 reports them unweighted,
        which drags the mean toward the map's centre. With ``recovery_proposal="scan"`` nothing
        is injected here: the laser update does it (:meth:`_inject_from_scan`), and a camera
        update leaves the request to the next scan.
        """
        c = self.config
        if self._pending_injection <= 0.0 or c.recovery_proposal == "scan":
            return 0
        p, self._pending_injection = self._pending_injection, 0.0
        rng = self._rng
        replace = rng.random(self.n_particles) < p
        injected = int(np.count_nonzero(replace))
        if injected == 0:
            return 0
        self._poses = self._poses.copy()
        self._poses[replace] = uniform_free_space(self.grid, rng, injected, c.init_clearance)
        return injected

    def _inject_from_scan(
        self, scan_loglik: Callable[[NDArray[np.float64]], NDArray[np.float64]], loglik: NDArray[np.float64]
    ) -> tuple[int, NDArray[np.float64]]:
        """Augmented MCL with ``recovery_proposal="scan"``: the particles the last resampling asked
        for are drawn from the search's hypotheses (:meth:`_search`) in proportion to this scan's
        likelihood — but only if the best of them explains the scan at least
        e^``recovery_min_log_ratio`` times better than the belief does: than the likelihood of
        the scan averaged over the belief weighed by it, Σᵢ wᵢ·pᵢ² / Σᵢ wᵢ·pᵢ with pᵢ = p(z | xᵢ)
        (tempered, as everywhere). That average is not lowered by a belief that is merely spread
        (its well-placed particles carry it) nor raised by one lucky particle of a wrong belief.

        Why the test: w_fast < w_slow says only that scans fit worse than they used to, and the
        long-term average was set elsewhere (scans in a room fit better than in a corridor with
        people in it). Injecting the best-matching poses of every such scan re-seeds, scan after
        scan, the twin the belief was about to rule out — in the office, the half-turned pose
        across the corridor, which fits almost as well — and the belief never settles; in a
        room that is almost symmetric, it hands a well-tracked robot over to the rotated twin of
        its pose. When no pose on the map explains the scan clearly better than the belief,
        there is nothing to recover to; when the robot has been carried off, the true pose soon
        does, once the robot sees something distinctive (e^3 to e^10 on the office's kidnappings).

        ``loglik`` are the particles' log-likelihoods of this scan; returned with the injected
        particles' entries replaced by theirs (already computed by the search). The scan thus
        counts twice for the injected particles — a deliberate mild sharpening, with the tempered
        beam likelihood, that lets a kidnapped robot's pose be found among many candidates.
        """
        c = self.config
        doubts, self._doubts = self._doubts, []
        if self._pending_injection <= 0.0:
            self._pool_idle += 1
            if self._pool_idle > POOL_IDLE_UPDATES:
                self._pool = np.zeros((0, 3))
            return 0, loglik
        self._pool_idle = 0
        p, self._pending_injection = self._pending_injection, 0.0
        hypotheses, h_loglik = self._search(scan_loglik)
        # the cameras' "not seen" since the last scan count against every hypothesis they would
        # have seen, and against the belief (below): a twin outside the view then wins
        h_loglik = h_loglik + sum(doubt.log_likelihood(hypotheses[:, :2]) for doubt in doubts)
        finite = np.isfinite(h_loglik)
        if not finite.any():
            return 0, loglik
        best = float(h_loglik[finite].max())
        # how well the belief explains the scan, averaged over the belief *after* the scan:
        # log(Σ wᵢ·pᵢ² / Σ wᵢ·pᵢ) — not fooled by a spread belief (its well-placed particles
        # count) nor by one lucky particle of a wrong belief (it counts as one)
        ll = _nan_as_impossible(loglik)
        _, predictive = normalize_log_weights(self._logw + ll)
        _, second = normalize_log_weights(self._logw + 2.0 * ll)
        belief = second - predictive if math.isfinite(predictive) else -math.inf
        belief += sum(doubt.belief_log_likelihood for doubt in doubts)
        if best - belief < c.recovery_min_log_ratio:
            return 0, loglik
        rng = self._rng
        replace = rng.random(self.n_particles) < p
        injected = int(np.count_nonzero(replace))
        if injected == 0:
            return 0, loglik
        w = np.where(finite, np.exp(h_loglik - best), 0.0)
        drawn = low_variance_sampler(w / w.sum(), rng, injected)
        self._poses = self._poses.copy()
        self._poses[replace] = hypotheses[drawn]
        loglik = loglik.copy()
        loglik[replace] = h_loglik[drawn]
        return injected, loglik

    def _search(
        self, scan_loglik: Callable[[NDArray[np.float64]], NDArray[np.float64]]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One step of the scan-proposal recovery's search for poses that explain the scans:
        returns the hypotheses (K, 3) and their log-likelihoods of this scan.

        The search keeps a pool of ``recovery_pool`` hypotheses between scans, moved by the
        odometry with the particles' motion model. At each step every hypothesis tries one
        jittered copy of itself (``recovery_jitter``) and keeps the better of the two (a
        hill climb into the narrow basin of the true pose, which a random draw rarely hits:
        about 0.2 m and 0.1 rad here); ``recovery_candidates`` fresh uniform free-space poses
        are weighed too; the pool keeps its best half and the best of the fresh poses. So the
        search accumulates over the scans of a recovery what one scan's worth of uniform
        candidates finds only by luck, at the cost of ~2·pool + candidates pose evaluations per
        scan while recovery runs (none otherwise; the pool is dropped after
        :data:`POOL_IDLE_UPDATES` scans without an injection request). The fresh half of the pool
        is not ranked against the climbed one: a pose near the truth but not yet aligned scores
        below a well-aligned wrong twin, and must get a few steps of climbing first.
        """
        c = self.config
        rng = self._rng
        n = self.n_particles
        size = c.recovery_pool if c.recovery_pool is not None else max(16, n // 8)
        fresh_count = c.recovery_candidates if c.recovery_candidates is not None else n
        pool = self._pool
        m = pool.shape[0]
        if m:
            trial = pool + rng.standard_normal((m, 3)) * np.asarray(c.recovery_jitter)
            trial[:, 2] = wrap_angle(trial[:, 2])
            both = _nan_as_impossible(scan_loglik(np.concatenate([pool, trial])))
            better = both[m:] > both[:m]
            pool = np.where(better[:, None], trial, pool)
            pool_loglik = np.where(better, both[m:], both[:m])
        else:
            pool_loglik = np.zeros(0)
        fresh = uniform_free_space(self.grid, rng, fresh_count, c.init_clearance)
        fresh_loglik = _nan_as_impossible(scan_loglik(fresh))
        keep_old = np.argsort(-pool_loglik, kind="stable")[: size // 2]
        keep_new = np.argsort(-fresh_loglik, kind="stable")[: size - keep_old.size]
        self._pool = np.concatenate([pool[keep_old], fresh[keep_new]])
        return self._pool, np.concatenate([pool_loglik[keep_old], fresh_loglik[keep_new]])

    def _no_change(self, injected: int = 0) -> UpdateResult:
        # Most reports change nothing (gated, or no particle in view): one shared result per
        # weight state, keyed as _weights_and_ess is.
        cached = self._unchanged
        if injected == 0 and cached is not None and cached[0] is self._logw:
            return cached[1]
        result = UpdateResult(0.0, self._weights_and_ess()[1], False, injected, False, self.n_particles, 0)
        if injected == 0:
            self._unchanged = (self._logw, result)
        return result

    # ------------------------------------------------------------------ estimates
    def estimate(self, kind: str = "mean") -> PoseEstimate:
        """The pose estimate and its covariance.

        ``kind="mean"``: the weighted mean of all particles (circular heading) — right for a
        unimodal belief, but between the hypotheses of a multi-modal one. ``kind="cluster"``: the
        mean of the heaviest cluster (see :meth:`cluster_estimate`), as amcl reports — the
        estimate to score global localization and kidnapping with.
        """
        if kind == "cluster":
            cluster = self.cluster_estimate()
            return PoseEstimate(cluster.mean, cluster.cov)
        if kind != "mean":
            raise ValueError(f"CoopMCL.estimate: kind must be 'mean' or 'cluster', got {kind!r}")
        w = self.weights
        mean = weighted_mean(self._poses, w)
        return PoseEstimate(mean, weighted_covariance(self._poses, w, mean))

    def cluster_estimate(self) -> ClusterEstimate:
        """The heaviest cluster of the belief (connected bins of ``MCLConfig.cluster_bin_xy`` ×
        ``cluster_bin_xy`` × ``cluster_bin_theta``): mean, covariance, its mass, the cluster count."""
        return cluster_estimate(self._poses, self.weights, self.config.cluster_bin_xy, self.config.cluster_bin_theta)

    def entropy(self) -> float:
        """Belief entropy (nats) by the weighted-histogram estimator (see filters.mcl.estimates)."""
        return belief_entropy(self._poses, self.weights, self.config.entropy_bin_xy, self.config.entropy_bin_theta)

    def effective_sample_size(self) -> float:
        return self._weights_and_ess()[1]

    def sample_error(self, reference_xy: ArrayLike) -> float:
        """The paper's error metric against a reference the caller brings (scoring only)."""
        return sample_error(self._poses, self.weights, reference_xy)

    def belief_raster(self, shape: tuple[int, int], n_headings: int = 1) -> NDArray[np.float32]:
        """(n_headings, H, W) particle mass over a fixed grid covering the whole map."""
        return belief_raster(self._poses, self.weights, self.grid.origin, (self.grid.width_m, self.grid.height_m),
                             shape, n_headings)

    def summary(self) -> dict[str, Any]:
        """Estimate, covariance, entropy and N_eff in one dict (for observations and logs)."""
        est = self.estimate()
        return {"mean": est.mean, "cov": est.cov, "entropy": self.entropy(),
                "ess": self.effective_sample_size(), "n_particles": self.n_particles}


@dataclass
class _ScanBlackout:
    """A run of refused scans: the stamp of its first and how many so far."""

    since: float
    refused: int = 0


def _blank_scan_reason(ranges: NDArray[np.float64], range_max: float, range_min: float) -> str | None:
    """Why the scan carries no range information — every beam at or beyond ``range_max`` (no
    return anywhere) or every beam at or below ``range_min`` — or None when a beam is usable."""
    if float(ranges.min()) >= range_max:
        return "every beam at or beyond the maximum range"
    if float(ranges.max()) <= range_min:
        return "every beam at or below the minimum range"
    return None


@dataclass(frozen=True)
class _CameraDoubt:
    """A camera's "not seen" that the belief gave a probability of e^``belief_log_likelihood``
    (below ``MCLConfig.negative_reset_probability``), kept until the next scan's recovery test."""

    camera: CameraModel
    foreground: NDArray[np.bool_] | None
    detection_probability: float
    belief_log_likelihood: float

    def log_likelihood(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """log p("not seen" | robot at xy) for hypotheses (K, 2): the negative update's model."""
        return negative_detection_model(xy, self.camera, self.foreground, self.detection_probability)[0]


def _sees_any(camera: CameraModel, xy: NDArray[np.float64]) -> bool:
    """Whether the camera sees any of the positions: its ``sees_any`` if it has one (the
    calibrated camera's stops at the first), else ``sees(xy).any()``."""
    fast = getattr(camera, "sees_any", None)
    return bool(fast(xy)) if fast is not None else bool(np.asarray(camera.sees(xy), dtype=bool).any())


def _checked_foreground(mask: Any, camera: CameraModel) -> NDArray[np.bool_] | None:
    """A detection's foreground mask as a boolean array of the camera's image shape (or None)."""
    if mask is None:
        return None
    mask = np.asarray(mask, dtype=bool)
    width, height = camera.image_size
    if mask.shape != (height, width):
        raise ValueError(
            f"CameraDetection.foreground has shape {mask.shape}, camera {camera.camera_id!r} "
            f"images are {(height, width)} (height, width)"
        )
    return mask


def _nan_as_impossible(loglik: NDArray[np.float64]) -> NDArray[np.float64]:
    """Log-likelihoods with NaN (a pose the model cannot evaluate, e.g. off the map) as −inf."""
    return np.where(np.isnan(loglik), -np.inf, loglik)
