"""The scripted zig-zag calibrator (the paper's Figure 2): straight legs through a camera's view.

Why legs through the view: Tsai's coplanar calibration needs floor points spread over the camera's
view (points on one line are degenerate), and the collector keeps a pair only 0.2 m from the last
one, so that every pair costs 0.2 m of new motion *inside* the view: 200 pairs are at least 40 m
of driving in view, 133 s at 0.3 m/s. Everything beyond that — driving outside the view, turning in
place, waiting behind a person — is what makes a calibration drive slow, so the driver chooses its
legs for pairs per second. It does not know where the view is (that is what it is calibrating),
only where the camera has reported it so far, and it works from its *estimated* pose only:

1. **approach**: follow an approach path (e.g. the scenario's path toward the camera), back and
   forth, until the camera detects the robot a few times in a row (one detection may be false);
2. **sweep**: again and again, drive the straight leg with the most expected pairs per second.

   *Where the view is* — an evidence grid (``cell``, 0.25 m) of where the camera saw the robot and
   where it did not, and, once the pairs span the floor in two directions, the image's outline
   mapped onto the floor by a pixel → floor homography fitted to the pairs so far (RANSAC; for
   steering only, not the calibration). A cell where the robot was seen is in view; one where it
   drove without being seen is, ever more surely, not, and so are its neighbours (the view's edge;
   floor the homography puts in view but a wall hides from the camera is found that way); the
   homography is trusted within ``_TRUST_RADIUS`` of a detection, a guess beyond; before it
   exists, unknown floor within ``search_radius`` of a detection may be in view (how the first
   legs find the view's extent).

   *Which leg* — candidates lie on lines ``spacing``/2 apart along the view's main axis (of
   twelve directions, the one cutting the predicted view into the longest legs: along a
   corridor) and, worth half, across it, clipped to the free space with ``clearance`` (closer
   to obstacles when nothing else fits, e.g. between pillars) and to the expected view. A leg's
   value is its expected length in view — floor that holds no pair yet counting more, and until
   the homography exists (the pairs still on one line) almost only new floor; its cost is the
   time to reach its start (a half-circle U-turn onto a line alongside, a straight line, or the
   shortest way round the walls, plus the turns in place) and to drive it.

   *When a leg ends* — at its end; when the detections stop for ``exit_distance`` (the view ends
   sooner than expected: the evidence now says so, the floor just ahead is doubted too, the
   whole rest of the leg when it never met the view); or when something the map does not show
   is in the way (a person waiting for the robot to pass: the laser shield replaced the command
   for a second, or no progress for five): the spot is avoided for 15 s, and the robot first
   moves half a metre toward open floor.
3. **done** when the collector is full: stop.

Every step is bounded: a choice is one pass over the candidates (no recursion, no retry loop but
one with the blocked spots forgotten), and with no leg worth driving the driver goes back to the
approach and searches again.

Interface for its callers (the ``zigzag`` policy, the world's self-calibration runs): ``reset()``,
then ``command(estimated_pose, detected) -> (v, ω)`` each tick (``blocked=True`` when the safety
layer replaced the last command). ``detected`` says whether the camera being calibrated reported
the marker in a frame that arrived this tick. The
:class:`~filters.calibration.self_calibration.PairCollector`, when given, tells when to stop and
which floor already holds pairs, and its pairs give the homography.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.calibration.self_calibration import PairCollector
from filters.maps import OccupancyGrid
from filters.navigation.planner import CostGrid, ShortestPaths, plan_route, thin_path
from filters.navigation.pursuit import PurePursuit
from filters.validation import plain, together, validated

_SAMPLE_STEP = 0.05  # m, along a leg's line when clipping it to free space and the view
_STALL_TICKS = 50  # approach: commands without 3 cm of progress: the robot is stuck, re-plan
_BLOCK_TICKS = 50  # sweep: commands with less than _BLOCK_PROGRESS m of progress along the plan ...
_BLOCK_PROGRESS = 0.12  # ... mean something is in the way (a person waiting for the robot to pass)
_HELD_TICKS = 12  # sweep: commands in a row the safety layer replaced: blocked
_ESCAPE_TICKS = 40  # the longest a move clear of a blocked spot may take
_BLOCK_MEMORY_TICKS = 150  # a blocked spot is avoided for this many commands, then tried again
_BLOCK_RADIUS = 0.6  # m around a blocked spot no leg may pass
_MIN_VALUE = 0.4  # m of expected in-view length: a leg worth less is not driven
_HOMOGRAPHY_PAIRS = 12  # pairs before the homography may predict the view
_MISS_FACTOR = 0.6  # each tick in a cell without a detection scales its chance of being in view
_IN_VIEW = 0.3  # expected-in-view threshold of the floor a leg is clipped to ...
_IN_VIEW_KNOWN = 0.5  # ... and once the homography predicts the view
_COVER_RADIUS = 0.15  # m: floor within this of a kept pair "holds a pair"
_ACROSS_WEIGHT = 0.5  # value of a leg across the main axis, per metre in view, relative to one along it
_TRUST_RADIUS = 1.0  # m from a detection within which the homography's view is trusted


@dataclass
@validated(
    plain(
        "spacing", "min_leg_length", "clearance", "exit_distance", "speed", "max_angular_speed", "turn_rate",
        "lookahead", "cell", "search_radius", "lost_distance",
        expected="> 0",
        ok=lambda v: math.isfinite(v) and v > 0,
    ),
    together(
        "confirm_detections", "confirm_window",
        expected="1 <= confirm_detections <= confirm_window",
        ok=lambda config: 1 <= int(config.confirm_detections) <= int(config.confirm_window),
    ),
)
class ZigZagConfig:
    """Geometry and speeds of the sweep (metres, m/s, rad/s; see the module docstring)."""

    spacing: float = 0.45
    min_leg_length: float = 0.6
    clearance: float = 0.36
    exit_distance: float = 0.5
    speed: float = 0.3
    max_angular_speed: float = 0.9
    turn_rate: float = 0.8
    lookahead: float = 0.35
    cell: float = 0.25
    search_radius: float = 1.2
    confirm_detections: int = 3
    confirm_window: int = 10
    lost_distance: float = 8.0


@dataclass
class _Leg:
    """The plan being driven: a pursuit through the transition onto the leg, and the leg itself."""

    pursuit: PurePursuit
    start: NDArray[np.float64]
    direction: NDArray[np.float64]
    length: float
    leg_from: float  # arc length along the pursuit's path where the leg proper begins
    since_detection: float = 0.0
    seen: bool = False


@dataclass
class _Candidate:
    start: NDArray[np.float64]
    end: NDArray[np.float64]
    value: float
    length: float


class ZigZagCalibrator:
    """Scripted calibration driver for one camera (see the module docstring).

    Args:
        grid: the robot's map (legs are clipped to its free space with clearance).
        approach_path: (K, 2) waypoints toward the camera, followed (back and forth) until the
            first detection; ``None``: wait in place (turning slowly) until a detection.
        collector: the pair collector being filled (optional): ``full`` stops the robot, its
            pairs say which floor holds pairs already and give the homography of the view.
        config: :class:`ZigZagConfig`.
        robot_radius: for the straight-line check of transitions (the robot is a disc).
        known_view: where the camera sees the marker, when that is known in advance (a floor
            mask of ``grid``'s shape: e.g. the view of an earlier calibration of the camera).
            The sweep then begins at once, and legs are planned on that view instead of on the
            evidence and the homography.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        approach_path: ArrayLike | None = None,
        collector: PairCollector | None = None,
        config: ZigZagConfig | None = None,
        robot_radius: float = 0.25,
        known_view: NDArray[np.bool_] | None = None,
    ) -> None:
        self.grid = grid
        self.config = config if config is not None else ZigZagConfig()
        self.collector = collector
        self._robot_clearance = robot_radius + 0.03
        self._approach_points = None if approach_path is None else np.asarray(approach_path, dtype=np.float64)
        if self._approach_points is not None and (
            self._approach_points.ndim != 2 or self._approach_points.shape[1] != 2
        ):
            raise ValueError(f"zig-zag: approach_path must be (K, 2), got shape {self._approach_points.shape}")
        self._costs = CostGrid(grid, radius=robot_radius + 0.05)
        cell = self.config.cell
        self._ev_shape = (max(1, math.ceil(grid.height_m / cell)), max(1, math.ceil(grid.width_m / cell)))
        self._origin = np.asarray(grid.origin[:2], dtype=np.float64)
        self._fine = 0.1
        self._fine_shape = (max(1, math.ceil(grid.height_m / self._fine)), max(1, math.ceil(grid.width_m / self._fine)))
        known = None if known_view is None else self._evidence_cells(known_view)
        # (a view too small for one evidence cell is no help: the driver searches as usual)
        self._known_view = known if known is not None and known.any() else None
        self.reset()

    def _evidence_cells(self, floor_mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """A floor mask of the map → the evidence-grid cells whose centre lies in it."""
        mask = np.asarray(floor_mask, dtype=bool)
        if mask.shape != self.grid.shape or not mask.any():
            raise ValueError(
                f"zig-zag: known_view must be a non-empty mask of the map's shape {self.grid.shape}, "
                f"got shape {mask.shape} with {int(mask.sum())} cells in view"
            )
        rows, cols = self._ev_shape
        yy, xx = np.mgrid[0:rows, 0:cols]
        centres = self._origin + (np.c_[xx.ravel(), yy.ravel()] + 0.5) * self.config.cell
        rc = self.grid.world_to_cell(centres)
        on_map = np.all((rc >= 0) & (rc < np.array(self.grid.shape)), axis=1)
        cells = np.zeros(rows * cols, dtype=bool)
        cells[on_map] = mask[rc[on_map, 0], rc[on_map, 1]]
        return cells.reshape(rows, cols)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Back to the approach phase with no evidence (call at the start of each episode)."""
        self.phase = "approach"
        self._approach: PurePursuit | None = None  # planned from the first pose seen (see _approach_command)
        self._approach_reversed = False
        self._history: list[NDArray[np.float64]] = []
        self._sweeps = 0
        self._leg: _Leg | None = None
        self._progress: list[float] = []
        self._last_xy: NDArray[np.float64] | None = None
        self._recent: list[bool] = []
        self._lost = 0.0
        self._tick = 0
        self._held = 0
        self._escape: PurePursuit | None = None
        self._escape_ticks = 0
        self._blocked: list[tuple[NDArray[np.float64], int]] = []
        self._hits = np.zeros(self._ev_shape, dtype=np.int32)
        self._misses = np.zeros(self._ev_shape, dtype=np.int32)
        self._covered = np.zeros(self._fine_shape, dtype=bool)
        self._pairs_seen = 0
        self._last_cover: NDArray[np.float64] | None = None
        self._anchor: NDArray[np.float64] | None = None
        self._axis = 0.0
        self._axis_from_view = False
        self._axis_fit_n = 0
        self._view_fit_n = -1
        self._view_mask: NDArray[np.bool_] | None = None
        self.legs_driven = 0
        if self._known_view is not None:
            self._view_mask = self._known_view
            self._set_axis(self._known_view)
            rows, cols = np.nonzero(self._known_view)
            self._anchor = self._origin + (np.array([cols.mean(), rows.mean()]) + 0.5) * self.config.cell
            self.phase = "sweep"
            self._sweeps = 1

    @property
    def done(self) -> bool:
        return self.phase == "done"

    @property
    def sweeps(self) -> int:
        """How often the sweep phase began (more than once: the view was lost and searched again)."""
        return self._sweeps

    # ------------------------------------------------------------------ the policy
    def command(
        self, estimated_pose: ArrayLike, detected: bool, collector_full: bool | None = None, blocked: bool = False
    ) -> tuple[float, float]:
        """(v, ω) for this tick from the robot's estimated pose and whether the camera saw it.
        ``blocked``: the safety layer replaced the last command (something is in the way) — the
        driver then gives up a leg sooner than by its own progress check."""
        c = self.config
        pose = np.asarray(estimated_pose, dtype=np.float64).reshape(3)
        self._tick += 1
        self._held = self._held + 1 if blocked else 0
        full = collector_full if collector_full is not None else (self.collector is not None and self.collector.full)
        step = 0.0 if self._last_xy is None else float(np.hypot(*(pose[:2] - self._last_xy)))
        self._last_xy = pose[:2].copy()
        self._recent = [*self._recent[-(c.confirm_window - 1) :], bool(detected)]
        self._history = [*self._history[-(_STALL_TICKS - 1) :], pose[:2].copy()]
        stalled = len(self._history) == _STALL_TICKS and float(np.hypot(*(self._history[-1] - self._history[0]))) < 0.03
        if stalled:
            self._history = []
        if full:
            self.phase = "done"
        if self.phase == "done":
            return 0.0, 0.0
        self._record(pose, bool(detected), step)
        if self._tick == 1 and float(self.grid.clearance(pose[None, :2])[0]) < self._robot_clearance + 0.1:
            self._start_escape(pose)  # a start right at a wall: into the open first
        if self._escape is not None:
            # Backing away from whatever stopped the robot, before the next plan.
            self._escape_ticks += 1
            if self._escape.done(pose) or stalled or self._escape_ticks > _ESCAPE_TICKS:
                self._escape = None
            else:
                return self._escape.command(pose)
        if self.phase == "approach":
            if stalled:
                self._back_to_approach(pose)  # stuck (against a person, a wall): re-plan, clear of it first
                self._start_escape(pose)
                return self._escape.command(pose)
            # A single detection may be false (a magenta shirt): wait for a few in a row.
            if sum(self._recent) < c.confirm_detections:
                return self._approach_command(pose)
            self.phase = "sweep"
            self._sweeps += 1
            self._leg = None
            if self._anchor is None:
                self._anchor = pose[:2].copy()
                self._axis = float(pose[2])
        if self._lost > c.lost_distance:
            # Lost the camera (or the sweep was started by false detections): search again.
            self._back_to_approach(pose)
            return self._approach_command(pose)
        if self._leg is None or self._leg_over(pose, bool(detected), step):
            if self._escape is not None:  # the leg was blocked: clear of the spot first
                self._leg = None
                return self._escape.command(pose)
            if not self._plan_leg(pose):
                self._back_to_approach(pose)
                return self._approach_command(pose)
        assert self._leg is not None
        return self._leg.pursuit.command(pose)

    def _start_escape(self, pose: NDArray[np.float64]) -> None:
        self._escape = self._escape_plan(pose)
        self._escape_ticks = 0
        self._history = []

    # ------------------------------------------------------------------ evidence
    def _cells(self, xy: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
        """Evidence-grid (row, col) of points, and whether they lie on the grid."""
        q = np.floor((np.asarray(xy, dtype=np.float64) - self._origin) / self.config.cell).astype(np.int64)
        rows, cols = self._ev_shape
        inside = (q[..., 1] >= 0) & (q[..., 1] < rows) & (q[..., 0] >= 0) & (q[..., 0] < cols)
        return np.clip(q[..., 1], 0, rows - 1), np.clip(q[..., 0], 0, cols - 1), inside

    def _record(self, pose: NDArray[np.float64], detected: bool, step: float) -> None:
        r, col, inside = self._cells(pose[:2])
        if inside:
            if detected:
                self._hits[r, col] += 1
            else:
                self._misses[r, col] += 1
        if detected:
            self._lost = 0.0
        else:
            self._lost += step
        self._cover(pose[:2] if detected else None)

    def _cover(self, detected_xy: NDArray[np.float64] | None) -> None:
        """Mark the floor near new pairs as holding one (the collector's pairs; without a
        collector, the detections every 0.2 m)."""
        new: list[NDArray[np.float64]] = []
        if self.collector is not None:
            if self.collector.n > self._pairs_seen:
                new = list(self.collector.world[self._pairs_seen :])
                self._pairs_seen = self.collector.n
        elif detected_xy is not None and (
            self._last_cover is None or float(np.hypot(*(detected_xy - self._last_cover))) >= 0.2
        ):
            self._last_cover = detected_xy.copy()
            new = [detected_xy]
        k = math.ceil(_COVER_RADIUS / self._fine)
        rows, cols = self._fine_shape
        for xy in new:
            cc, rr = np.floor((xy - self._origin) / self._fine).astype(int)
            self._covered[max(0, rr - k + 1) : min(rows, rr + k), max(0, cc - k + 1) : min(cols, cc + k)] = True

    def _prior(self) -> NDArray[np.float64]:
        """(rows, cols) on the evidence grid: how likely the camera sees the robot in each cell."""
        c = self.config
        if self._known_view is not None:
            return np.where(self._known_view | (self._hits > 0), 1.0, 0.0)
        seen = self._hits > 0
        base = np.zeros(self._ev_shape)
        if seen.any():
            gap = cv2.distanceTransform((~seen).astype(np.uint8), cv2.DIST_L2, 3) * c.cell
            base[gap <= c.search_radius] = 0.35
            view = self._predicted_view()
            if view is not None:
                # The homography extrapolates: trusted near the detections, a guess further out.
                base[~view] = np.minimum(base[~view], 0.1)
                base[view] = np.where(gap[view] <= _TRUST_RADIUS, 0.9, 0.4)
        # Not seen where it drove means not in view there, and probably next to it either (the
        # view's edge, floor a wall hides): the misses of a cell count for its neighbours too.
        misses = np.where(seen, 0, np.minimum(self._misses, 40)).astype(np.float32)
        spread = cv2.dilate(misses, np.ones((3, 3), np.uint8))
        prior = base * np.power(_MISS_FACTOR, np.maximum(misses, spread - 1.0))
        prior[seen] = 1.0
        return prior

    def _predicted_view(self) -> NDArray[np.bool_] | None:
        """Evidence-grid cells inside the image's outline mapped to the floor by a homography
        fitted to the pairs (None while the pairs do not span the floor in two directions)."""
        if self._known_view is not None:
            return self._known_view
        col = self.collector
        if col is None or col.n < _HOMOGRAPHY_PAIRS:
            return None
        if self._view_fit_n >= 0 and col.n - self._view_fit_n < 5:
            return self._view_mask
        self._view_fit_n = col.n
        world, pixels = col.world, col.pixels
        spread = np.linalg.svd(world - world.mean(axis=0), compute_uv=False) / math.sqrt(len(world))
        h, inliers = None, None
        if spread[-1] >= 0.12:
            # RANSAC: one false detection (a pair with a random pixel) would bend a plain fit.
            h, inliers = cv2.findHomography(pixels, world, cv2.RANSAC, 0.1, maxIters=500, confidence=0.99)
        mask = None
        if h is not None and inliers is not None and inliers.mean() >= 0.7:
            good = inliers.ravel().astype(bool)
            q = np.c_[pixels[good], np.ones(int(good.sum()))] @ h.T
            side = float(np.sign(np.median(q[:, 2])))
            residual = np.hypot(*(_apply_homography(h, pixels[good]) - world[good]).T)
            if side != 0 and np.all(np.sign(q[:, 2]) == side) and float(np.median(residual)) <= 0.1:
                width, height = col.image_size
                u, v = np.meshgrid(np.linspace(0.03, 0.97, 81) * width, np.linspace(0.03, 0.97, 61) * height)
                q = np.c_[u.ravel(), v.ravel(), np.ones(u.size)] @ h.T
                ok = q[:, 2] * side > 1e-9
                floor = q[ok, :2] / q[ok, 2:]
                floor = floor[np.hypot(*(floor - world.mean(axis=0)).T) <= 12.0]
                r, cc, inside = self._cells(floor)
                mask = np.zeros(self._ev_shape, dtype=np.uint8)
                mask[r[inside], cc[inside]] = 1
                mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool)
                if not self._axis_from_view or col.n >= 60 > self._axis_fit_n:
                    self._set_axis(mask)
        self._view_mask = mask
        return mask

    def _set_axis(self, mask: NDArray[np.bool_]) -> None:
        """The legs' main direction: of 12 directions, the one whose lines cut the predicted
        view's free floor into the longest legs on average (fewest turns for the floor covered;
        in a corridor, along it)."""
        c = self.config
        rc = np.argwhere(mask)
        xy = self._origin + (rc[:, ::-1] + 0.5) * c.cell
        xy = xy[self.grid.clearance(xy) >= c.clearance]
        if len(xy) < 4:
            return
        centre = xy.mean(axis=0)
        half = float(np.max(np.hypot(*(xy - centre).T))) + c.cell
        s = np.arange(-half, half + 1e-9, _SAMPLE_STEP)
        offsets = np.arange(-math.ceil(half / c.spacing), math.ceil(half / c.spacing) + 1) * c.spacing
        min_samples = round(c.min_leg_length / _SAMPLE_STEP)
        best, best_score = None, 0.0
        for angle in np.arange(12) * math.pi / 12:
            along = np.array([math.cos(angle), math.sin(angle)])
            across = np.array([-along[1], along[0]])
            pts = centre + s[None, :, None] * along + offsets[:, None, None] * across
            r, cc, inside = self._cells(pts)
            ok = inside & mask[r, cc] & (self.grid.clearance(pts) >= c.clearance)
            runs = [hi - lo for line in ok for lo, hi in _runs(line) if hi - lo >= min_samples]
            if runs and float(np.mean(runs)) > best_score:
                best, best_score = float(angle), float(np.mean(runs))
        if best is None:
            return
        self._axis = best
        self._axis_from_view = True
        self._axis_fit_n = self.collector.n if self.collector is not None else 0

    # ------------------------------------------------------------------ legs
    def _leg_over(self, pose: NDArray[np.float64], detected: bool, step: float) -> bool:
        """Whether the leg being driven is over (see the module docstring); updates the evidence
        of a leg that left the view early."""
        c = self.config
        leg = self._leg
        pursuit = leg.pursuit
        self._progress = [*self._progress[-(_BLOCK_TICKS - 1) :], pursuit.progress]
        recent = self._progress[-1] - self._progress[max(0, len(self._progress) - _HELD_TICKS)]
        held = self._held >= _HELD_TICKS and recent < _BLOCK_PROGRESS
        if held or (len(self._progress) == _BLOCK_TICKS and self._progress[-1] - self._progress[0] < _BLOCK_PROGRESS):
            self._held = 0
            # Something the map does not show is in the way: avoid that spot for a while.
            self._blocked.append((pursuit.point_at(pursuit.progress + 0.3), self._tick))
            self._start_escape(pose)
            return True
        if pursuit.done(pose):
            return True
        if pursuit.progress < leg.leg_from - 1e-9:
            return False  # still on the way to the leg
        s = float((pose[:2] - leg.start) @ leg.direction)
        if s >= leg.length - 0.05:
            return True
        if detected:
            leg.since_detection = 0.0
            leg.seen = True
            return False
        leg.since_detection += step
        if leg.since_detection > c.exit_distance:
            # The view ends sooner than expected: doubt the floor just ahead too — the whole
            # rest of the leg when it has not met the view at all.
            n = max(1, math.ceil((leg.length - s) / c.cell)) if not leg.seen else 3
            ahead = pose[:2] + np.outer(np.arange(1, n + 1) * c.cell, leg.direction)
            r, cc, inside = self._cells(ahead)
            self._misses[r[inside], cc[inside]] += 3
            return True
        return False

    def _plan_leg(self, pose: NDArray[np.float64]) -> bool:
        """Choose the leg with the most expected pairs per second and plan the way onto it;
        False when no leg is worth driving."""
        c = self.config
        self._blocked = [(p, t) for p, t in self._blocked if self._tick - t <= _BLOCK_MEMORY_TICKS]
        prior = self._prior()
        candidates = self._candidates(prior, c.clearance)
        if not candidates:
            # Tight floor (between pillars): legs closer to the obstacles, as close as the laser
            # shield lets the robot go, rather than none.
            candidates = self._candidates(prior, self._robot_clearance + 0.03)
        if not candidates:
            self._leg = None
            return False
        tree = self._costs.dijkstra(pose[:2])
        best, best_rate, best_way = None, 0.0, None
        for cand in candidates:
            way = self._transition(pose, cand, tree, prior)
            if way is None or self._through_blocked(np.vstack([pose[:2], *way[0], cand.start, cand.end])):
                continue
            _, seconds, bonus = way
            rate = (cand.value + bonus) / (seconds + cand.length / c.speed)
            if rate > best_rate:
                best, best_rate, best_way = cand, rate, way
        if best is None or best_way is None:
            self._leg = None
            if self._blocked:
                self._blocked = []  # every way was blocked: try them again rather than give up
                return self._plan_leg(pose)
            return False
        points = np.vstack([pose[:2], *best_way[0], best.start])
        leg_from = float(np.sum(np.hypot(*np.diff(points, axis=0).T)))
        pursuit = self._pursuit(np.vstack([points, best.end]))
        direction = (best.end - best.start) / best.length
        # (the pursuit drops repeated points: the leg begins where its path reaches the start)
        self._leg = _Leg(pursuit, best.start.copy(), direction, best.length, min(leg_from, pursuit.length))
        self._progress = []
        self.legs_driven += 1
        return True

    def _transition(
        self, pose: NDArray[np.float64], cand: _Candidate, tree: ShortestPaths, prior: NDArray[np.float64]
    ) -> tuple[list[NDArray[np.float64]], float, float] | None:
        """The way from the robot onto a leg's start: (waypoints between, seconds, expected
        in-view length on the way); None when the start cannot be reached.

        A leg back alongside the last one is reached by a half-circle (a U-turn that keeps
        collecting pairs, slower the tighter it is), a start in sight by a straight line (with
        turns in place before and after), anything else by the shortest way round the walls."""
        c = self.config
        heading = np.array([math.cos(pose[2]), math.sin(pose[2])])
        direction = (cand.end - cand.start) / cand.length
        gap = cand.start - pose[:2]
        d = float(np.hypot(*gap))
        if d < 0.25:
            return [], d / c.speed + _angle(heading, direction) / c.turn_rate, 0.0
        if float(heading @ direction) < -0.8:
            arc = self._u_turn(pose[:2], heading, cand.start)
            if arc is not None:
                points, seconds = arc
                return points, seconds, self._worth(np.vstack([pose[:2], *points, cand.start]), prior)
        if self._segment_clear(pose[:2], cand.start):
            bearing = gap / d
            turn = _angle(heading, bearing) + _angle(bearing, direction)
            return [], d / c.speed + turn / c.turn_rate, self._worth(np.vstack([pose[:2], cand.start]), prior)
        goal = int(self._costs.cell_of(cand.start)[0])
        travel = float(tree.dist[goal])
        if not math.isfinite(travel):
            return None
        route = thin_path(tree.path_to(goal))
        turn = _angle(heading, direction) + 0.5 * math.pi
        return list(route[1:-1]), travel / c.speed + turn / c.turn_rate, 0.0

    def _u_turn(
        self, here: NDArray[np.float64], heading: NDArray[np.float64], start: NDArray[np.float64]
    ) -> tuple[list[NDArray[np.float64]], float] | None:
        """Waypoints of a half-circle from ``here`` (driving ``heading``) onto a start alongside,
        driven the other way, bulging forward; with the straight piece before or after it that
        the starts' stagger needs. None when it is too tight, too wide or not clear of walls."""
        c = self.config
        normal = np.array([-heading[1], heading[0]])
        lateral = float((start - here) @ normal)
        ahead = float((start - here) @ heading)
        if not 0.3 <= abs(lateral) <= 2.0 or abs(ahead) > 1.5:
            return None
        radius = 0.5 * abs(lateral)
        begin = here + max(ahead, 0.0) * heading
        centre = begin + 0.5 * lateral * normal
        angles = np.linspace(0.0, math.pi, 9)
        side = math.copysign(1.0, lateral)
        arc = [centre - side * radius * math.cos(a) * normal + radius * math.sin(a) * heading for a in angles]
        points = ([begin] if ahead > 0.05 else []) + arc
        if not self._path_clear(np.vstack([here, *points, start]), self._robot_clearance + 0.04):
            return None
        v = c.speed * min(1.0, 2.0 * radius / (radius + 0.75))  # a tight turn mixes forward-left with turning in place
        return points, abs(ahead) / c.speed + math.pi * radius / v

    def _worth(self, path: NDArray[np.float64], prior: NDArray[np.float64]) -> float:
        """Expected in-view length (m, floor holding no pair yet counting more) along a polyline."""
        seg = np.diff(path, axis=0)
        lengths = np.hypot(*seg.T)
        total = float(lengths.sum())
        if total < _SAMPLE_STEP:
            return 0.0
        s = np.arange(0.5 * _SAMPLE_STEP, total, _SAMPLE_STEP)
        cum = np.r_[0.0, np.cumsum(lengths)]
        i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        t = (s - cum[i]) / np.maximum(lengths[i], 1e-12)
        pts = path[i] + t[:, None] * seg[i]
        return float(self._sample_worth(pts, prior).sum())

    def _sample_worth(self, pts: NDArray[np.float64], prior: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per point (…, 2): its expected in-view length for one sample step."""
        r, cc, inside = self._cells(pts)
        p = np.where(inside, prior[r, cc], 0.0)
        fq = np.floor((pts - self._origin) / self._fine).astype(np.int64)
        frows, fcols = self._fine_shape
        fin = (fq[..., 0] >= 0) & (fq[..., 0] < fcols) & (fq[..., 1] >= 0) & (fq[..., 1] < frows)
        rows, cols = np.clip(fq[..., 1], 0, frows - 1), np.clip(fq[..., 0], 0, fcols - 1)
        covered = fin & self._covered[rows, cols]
        # Until the pairs span the floor in two directions (no homography yet), new floor is what
        # counts: pairs on one line cannot calibrate, however many.
        again = 0.4 if self._view_mask is not None else 0.1
        return p * np.where(covered, again, 1.0) * _SAMPLE_STEP

    def _candidates(self, prior: NDArray[np.float64], clearance: float) -> list[_Candidate]:
        """Legs on the lines of both directions through the expected view, both ways round."""
        c = self.config
        rc = np.argwhere(prior >= _IN_VIEW)
        if rc.shape[0] == 0 or self._anchor is None:
            return []
        xy = self._origin + (rc[:, ::-1] + 0.5) * c.cell
        anchor = self._anchor
        half = float(np.max(np.hypot(*(xy - anchor).T))) + c.cell + 0.5
        s = np.arange(-half, half + 1e-9, _SAMPLE_STEP)
        n_lines = math.ceil(half / (0.5 * c.spacing))
        offsets = np.arange(-n_lines, n_lines + 1) * 0.5 * c.spacing
        pad = round(0.15 / _SAMPLE_STEP)
        min_samples = round(c.min_leg_length / _SAMPLE_STEP)
        out: list[_Candidate] = []
        # Once the homography outlines the view, legs end where it is likely (turns outside the
        # view are time lost); before, they reach into the unknown floor next to the detections.
        clip_at = _IN_VIEW_KNOWN if self._view_mask is not None else _IN_VIEW
        # Across the main axis, legs are short and turns many: worth half, they fill what the
        # long legs cannot reach.
        for angle, weight in ((self._axis, 1.0), (self._axis + 0.5 * math.pi, _ACROSS_WEIGHT)):
            along = np.array([math.cos(angle), math.sin(angle)])
            across = np.array([-along[1], along[0]])
            pts = anchor + s[None, :, None] * along + offsets[:, None, None] * across  # (L, S, 2)
            ok = self.grid.clearance(pts) >= clearance
            r, cc, inside = self._cells(pts)
            p = np.where(inside, prior[r, cc], 0.0)
            worth = self._sample_worth(pts, prior)
            for line in range(len(offsets)):
                for lo, hi in _runs(ok[line]):
                    seen = np.flatnonzero(p[line, lo:hi] >= clip_at)
                    if seen.size == 0:
                        continue
                    i0 = max(lo, lo + int(seen[0]) - pad)
                    i1 = min(hi - 1, lo + int(seen[-1]) + pad)
                    if i1 - i0 < min_samples:
                        continue
                    value = weight * float(worth[line, i0 : i1 + 1].sum())
                    if value < _MIN_VALUE:
                        continue
                    a, b = pts[line, i0], pts[line, i1]
                    length = float(np.hypot(*(b - a)))
                    out.append(_Candidate(a, b, value, length))
                    out.append(_Candidate(b, a, value, length))
        return out

    def _through_blocked(self, path: NDArray[np.float64]) -> bool:
        """Whether a polyline from the robot passes a spot found blocked lately: within
        ``_BLOCK_RADIUS`` of it, or within half that over its first metre (the robot stands right
        next to the spot; a way that turns away from it is fine)."""
        if not self._blocked:
            return False
        seg = np.diff(path, axis=0)
        lengths = np.hypot(*seg.T)
        cum = np.r_[0.0, np.cumsum(lengths)]
        s = np.arange(0.1, cum[-1] + 1e-9, 0.1)
        if s.size == 0:
            return False
        i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        pts = path[i] + ((s - cum[i]) / np.maximum(lengths[i], 1e-12))[:, None] * seg[i]
        radius = np.where(s < 1.0, 0.5 * _BLOCK_RADIUS, _BLOCK_RADIUS)
        return any(bool(np.any(np.hypot(*(pts - spot).T) < radius)) for spot, _ in self._blocked)

    def _escape_plan(self, pose: NDArray[np.float64]) -> PurePursuit:
        """Half a metre toward the most open direction on the map (turning as little as it can):
        away from whatever stopped the robot, before the next plan."""
        best, best_score = None, -math.inf
        for k in range(12):
            th = pose[2] + k * math.pi / 6
            u = np.array([math.cos(th), math.sin(th)])
            d = np.arange(0.1, 1.01, 0.1)
            ok = self.grid.clearance(pose[:2] + d[:, None] * u) >= self._robot_clearance + 0.05
            free = float(d[np.argmin(ok)] - 0.1) if not ok.all() else 1.0
            score = free - 0.1 * abs(math.remainder(k * math.pi / 6, 2 * math.pi))
            if self._blocked:
                spot = self._blocked[-1][0]
                score += 0.3 * float(np.hypot(*(pose[:2] + 0.5 * u - spot)))
            if score > best_score:
                best, best_score = pose[:2] + max(0.2, min(0.5, free)) * u, score
        return self._pursuit(np.vstack([pose[:2], best]))

    def _segment_clear(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
        """Whether the robot can drive straight from a to b (disc clearance sampled along it)."""
        return self._path_clear(np.vstack([a, b]), self._robot_clearance)

    def _path_clear(self, path: NDArray[np.float64], clearance: float) -> bool:
        for a, b in itertools.pairwise(path):
            n = max(2, math.ceil(float(np.hypot(*(b - a))) / _SAMPLE_STEP) + 1)
            pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
            if not np.all(self.grid.clearance(pts) >= clearance):
                return False
        return True

    # ------------------------------------------------------------------ approach
    def _back_to_approach(self, pose: NDArray[np.float64]) -> None:
        self.phase = "approach"
        self._recent = []
        self._leg = None
        if self._approach_points is not None:
            # Resume the approach path from its point nearest the robot.
            pts = self._approach_points
            i = int(np.argmin(np.hypot(*(pts - pose[:2]).T)))
            route = plan_route(self.grid, pose[:2], pts[i], self.config.clearance)
            head = np.asarray(route if route is not None else [pose[:2]], dtype=np.float64)
            self._approach = self._pursuit(np.vstack([head, pts[i:]]), approach=True)
            self._approach_reversed = False

    def _approach_command(self, pose: NDArray[np.float64]) -> tuple[float, float]:
        if self._approach_points is None:
            return 0.0, 0.3  # look around in place until a camera reports the robot
        if self._approach is None:
            self._back_to_approach(pose)
        if self._approach.done(pose):
            pts = self._approach_points[::-1] if not self._approach_reversed else self._approach_points
            self._approach_reversed = not self._approach_reversed
            self._approach = self._pursuit(np.vstack([pose[:2], pts]), approach=True)
        return self._approach.command(pose)

    def _pursuit(self, points: NDArray[np.float64], approach: bool = False) -> PurePursuit:
        c = self.config
        pts = np.asarray(points, dtype=np.float64)
        keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-6])
        pts = pts[keep]
        if len(pts) == 1:
            pts = np.vstack([pts, pts])
        return PurePursuit(
            pts,
            speed=c.speed,
            lookahead=0.5 if approach else c.lookahead,
            max_angular_speed=c.max_angular_speed,
        )


def _angle(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Unsigned angle (rad) between two unit vectors."""
    return float(math.acos(max(-1.0, min(1.0, float(a @ b)))))


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[lo, hi) index ranges of the True runs of a 1-D mask."""
    d = np.diff(np.r_[0, mask.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _apply_homography(h: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    q = np.c_[p, np.ones(len(p))] @ h.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return q[:, :2] / q[:, [2]]
