"""``CoopMCL-Calibrate-v0``: collect the pairs that calibrate a camera, quickly and without getting lost."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from coopmcl_env.envs.base import CoopMCLEnv
from coopmcl_env.envs.config import base_default_config
from coopmcl_env.envs.observations import raster_window
from coopmcl_env.world.appearance import DEFAULT_ROBOT
from coopmcl_env.world.visibility import visible_floor_mask
from filters.calibration.self_calibration import (
    COVERAGE_GRID,
    PROVISIONAL_P_D,
    PROVISIONAL_SIGMA,
    PairCollector,
    PoseSynchroniser,
    data_sheet_constants,
)
from filters.calibration.tsai import CalibrationInputError
from filters.mcl.camera_interface import CameraModel
from filters.mcl.estimates import BeliefSummary
from filters.mcl.filter import UpdateResult
from filters.messages import CameraDetection, OdometryIncrement


class CalibrateEnv(CoopMCLEnv):
    """
    ## Description

    The paper's Section 3.1 as a task: the robot knows its pose (laser MCL in position tracking
    from a known start) but not camera ``calibration.camera``'s parameters. It must drive
    through that camera's view so that the camera sees its marker at many places: each frame in
    which the robot's detector finds the marker gives a pair (the robot's *estimated* position at
    the frame's stamp, the marker pixel), kept when it is at least ``calibration.min_spacing_m``
    (0.2 m) from the last kept one (:class:`filters.calibration.self_calibration.PairCollector`),
    until ``calibration.pairs`` (200). Then Tsai's coplanar calibration runs
    (``PairCollector.calibrate``) and the calibrated model is scored against the truth: the RMS
    floor error of pixel → floor over the camera's true view. A zig-zag through the view (the
    ``zigzag`` policy, on ``filters.navigation.zigzag``) solves it by hand; the pairs must spread
    over the image and across the floor (pairs on one line cannot calibrate), and the robot must
    not lose its pose on the way (the pairs would be wrong).

    ## Action Space

    As ``CoopMCL-Localize-v0``: ``Discrete(5)`` (forward, forward-left, forward-right, turn
    left, turn right) by default, or ``Box(-1, 1, (2,), float32)`` with
    ``action.type = "continuous"``.

    ## Observation Space

    As ``CoopMCL-Localize-v0`` (``raster``, ``summary``, ``laser``, ``cameras``) plus ``task``;
    the raster's last channel shows where the kept pairs lie (the robot does not know the
    camera's view — that is what it is calibrating):

    | Key  | Index               | Observation                                              | Min | Max |
    |------|---------------------|----------------------------------------------------------|-----|-----|
    | task | 0 … max_cameras−1   | one-hot: which camera slot is being calibrated           | 0   | 1   |
    | task | max_cameras         | kept pairs / target                                      | 0   | 1   |
    | task | … + 1 … + 16        | per image cell (4×4, row-major): its pairs / (target/16) | 0   | 1   |
    | task | … + 17              | distance from the last kept pair / min spacing           | 0   | 1   |
    | task | … + 18              | the belief's spread / ``calibration.lost_m``             | 0   | 1   |

    ## Rewards

    ``reward.pair`` (0.05) per newly kept pair; ``reward.coverage`` (1) × the gain in the share
    of image cells holding a pair; on calibration ``reward.quality`` (5) ×
    min(1, target / floor RMS) with target ``calibration.floor_rms_target_m`` (5 cm); minus
    ``reward.lost`` (5) when the robot loses its pose; minus ``reward.collision`` (1) per
    collision and ``reward.step_cost`` (0) per step; plus ``reward.success`` (0) on success.
    Every term is in ``info["reward_terms"]``.

    ## Starting State

    A free pose drawn from ``np_random`` within ``calibration.start_radius_m`` (3 m) of the
    camera's view (or ``reset(options={"pose": ...})``), the belief a Gaussian around it with
    standard deviations ``calibration.start_std`` (5 cm, 5 cm, 2°). The camera is
    ``calibration.camera`` (None: drawn per episode).

    ## Episode End

    * Termination — the pairs are complete and the camera calibrated (``is_success`` when the
      floor RMS error is at most ``calibration.floor_rms_target_m``; a failed calibration, e.g.
      pairs on a line, ends the episode unsuccessfully); or the robot is lost: its estimate is
      more than ``calibration.lost_m`` (1 m) from the truth.
    * Truncation — ``time_limit`` (450 s) elapsed. Why 450 s: the pairs alone take time — 200
      pairs at least 0.2 m apart are at least 40 m of driving inside the view, 133 s at 0.3 m/s,
      before any turn, detour or wait for a passer-by — and the limit leaves the reference solver
      (the zig-zag) time to spare on its slowest measured start, so that a truncation means a
      solver that wastes time, not one that met the corridor's walker once too often (its
      times: ``docs/agents.md``).

    The filter runs without augmented-MCL recovery (``filter.recovery = False``): the robot
    tracks a pose it was given, and an episode ends as soon as the estimate is 1 m off, so the
    random particles recovery injects could only hurt — when a passer-by spoils the scans, one
    of them explaining the spoiled scan better than the true pose made the estimate jump metres
    (a "lost" episode the drive could not avoid). ``config={"filter": {"recovery": True}}`` brings
    it back.

    ``info`` adds ``camera``, ``pairs``, ``image_coverage``, ``calibrated``, ``floor_rms_m``
    (None until calibrated), ``reprojection_rms_px`` and ``lost``.

    ## Arguments

    As ``CoopMCL-Localize-v0``, plus the ``calibration`` section of :meth:`default_config`.

    >>> import gymnasium as gym
    >>> env = gym.make("coopmcl_env:CoopMCL-Calibrate-v0", config={"calibration": {"camera": "cam1"}})
    >>> obs, info = env.reset(seed=0)
    >>> info["pairs"]
    0

    ## Version History

    * v0: initial version. Revised defaults (before any release): ``time_limit`` 300 → 450 s (the
      reference zig-zag needs 200–330 s; 300 s left it no margin) and ``filter.recovery`` off
      (see Episode End); rewards, observations and the task are otherwise unchanged.
    """

    @classmethod
    def default_config(cls) -> dict[str, Any]:
        base = base_default_config()
        base["calibration"] = {
            "camera": None,
            "pairs": 200,
            "min_spacing_m": 0.2,
            "lost_m": 1.0,
            "floor_rms_target_m": 0.05,
            "start_radius_m": 3.0,
            "start_std": [0.05, 0.05, math.radians(2.0)],
        }
        base["time_limit"] = 450.0
        base["cameras"]["enabled"] = False  # the filter tracks with the laser; the camera is what is unknown
        # Position tracking from a known start: no kidnap recovery (see Episode End).
        base["filter"] = {"recovery": False}
        base["reward"] = {
            "entropy": 0.0,
            "step_cost": 0.0,
            "collision": 1.0,
            "success": 0.0,
            "pair": 0.05,
            "coverage": 1.0,
            "quality": 5.0,
            "lost": 5.0,
        }
        return base

    @classmethod
    def _check_config(cls, cfg: dict[str, Any]) -> None:
        super()._check_config(cfg)
        cal = cfg["calibration"]
        for key in ("min_spacing_m", "lost_m", "floor_rms_target_m", "start_radius_m"):
            if not cal[key] > 0:
                raise ValueError(f"config key 'calibration.{key}' must be > 0, got {cal[key]!r}")
        if cal["pairs"] < 7:
            raise ValueError(f"config key 'calibration.pairs' must be >= 7 (Tsai's minimum), got {cal['pairs']}")
        std = cal["start_std"]
        if len(std) != 3 or not all(isinstance(v, (int, float)) and v >= 0 for v in std):
            raise ValueError(f"config key 'calibration.start_std' must be three numbers >= 0, got {std!r}")

    def _build(self) -> None:
        super()._build()
        cal = self.config["calibration"]
        if not self.camera_ids:
            raise ValueError(f"scenario {self.scenario.name!r} has no camera to calibrate")
        if cal["camera"] is not None and cal["camera"] not in self.camera_ids:
            raise ValueError(
                f"config key 'calibration.camera': {cal['camera']!r} is not one of {list(self.camera_ids)}"
            )
        self.marker_height = float(DEFAULT_ROBOT.marker_height)
        self._true_views = {
            cid: visible_floor_mask(cam.true_camera, self.scenario.grid, self.marker_height)
            for cid, cam in self.world.cameras.items()
        }
        self._start_cells = {
            cid: self._cells_near(mask, cal["start_radius_m"]) for cid, mask in self._true_views.items()
        }
        self.target = self.camera_ids[0]
        self.collector = self._new_collector(self.target)
        self.sync = PoseSynchroniser(duration=2.0)
        self._pair_view = np.zeros((self.config["observation"]["raster_size"],) * 2, dtype=np.uint8)

    def _perception_cameras(self, models: Mapping[str, CameraModel]) -> tuple[str, ...]:
        """Every camera: the robot detects its marker in the frames of the one it calibrates."""
        return self.camera_ids

    def _robot_task_state(self) -> dict[str, Any]:
        """The task's side of :meth:`robot_state`: the camera being calibrated and the robot's
        own pair collector (its estimated positions and the marker pixels — nothing of the
        truth), which tells a scripted driver where pairs are still missing and when to stop."""
        return {"camera": self.target, "collector": self.collector}

    def _cells_near(self, view: NDArray[np.bool_], radius: float) -> NDArray[np.int64]:
        """Free cells (with clearance for the robot) within ``radius`` of a camera's true view."""
        import cv2

        grid = self.scenario.grid
        distance = cv2.distanceTransform((~view).astype(np.uint8), cv2.DIST_L2, 5) * grid.resolution
        clearance = self.world.config.robot.radius + grid.resolution
        cells = np.argwhere((distance <= radius) & grid.free & (grid.distance >= clearance))
        if cells.shape[0] == 0:
            raise ValueError(f"no free cell within {radius} m of a camera's view on map {grid.name!r}")
        return cells

    def _new_collector(self, camera_id: str) -> PairCollector:
        intr = self.world.cameras[camera_id].spec.intrinsics
        cal = self.config["calibration"]
        return PairCollector((intr.width, intr.height), target=cal["pairs"], min_spacing=cal["min_spacing_m"])

    # ------------------------------------------------------------------ episode
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict]:
        # The camera and the start are chosen before the world is reset, from the same np_random.
        super(CoopMCLEnv, self).reset(seed=seed)
        self._seed_filter_stream(seed)
        options = {} if options is None else dict(options)
        cal = self.config["calibration"]
        if cal["camera"] is None:
            self.target = self.camera_ids[int(self.np_random.integers(len(self.camera_ids)))]
        else:
            self.target = cal["camera"]
        if "pose" in options or self.config["start"]["pose"] is not None:
            return super().reset(seed=None, options=options)
        # A start near the view, clear of walls; people are placed by the world's reset, so a
        # start that meets one is drawn again (deterministically: the draws come from np_random).
        for _ in range(20):
            options["pose"] = self._start_pose()
            try:
                return super().reset(seed=None, options=options)
            except ValueError as exc:
                if "person" not in str(exc):
                    raise
        raise RuntimeError(f"no start pose near camera {self.target!r}'s view clear of the people")

    def _start_pose(self) -> list[float]:
        grid = self.scenario.grid
        cells = self._start_cells[self.target]
        for _ in range(100):
            r, c = cells[int(self.np_random.integers(cells.shape[0]))]
            xy = grid.cell_to_world(np.array([r, c])) + (self.np_random.random(2) - 0.5) * grid.resolution
            pose = np.array([xy[0], xy[1], self.np_random.uniform(-math.pi, math.pi)])
            if self.world.robot.is_free(pose):
                return pose.tolist()
        raise RuntimeError(f"no free start pose near camera {self.target!r}'s view")

    def _reset_task(self, options: dict[str, Any]) -> None:
        std = np.asarray(self.config["calibration"]["start_std"], dtype=np.float64)
        self.filter.reset_tracking(self.world.true_pose, np.square(std), self.filter_rng)
        self.collector = self._new_collector(self.target)
        self.sync.clear()
        self._pair_view[:] = 0
        self._new_pairs = 0
        self._coverage_before = 0.0
        self.calibrated = False
        self.calibration_failed: str | None = None
        self.floor_rms_m: float | None = None
        self.reprojection_rms_px: float | None = None
        self.lost = False

    def begin_step(self, action: Any) -> Iterator[tuple[float, float]]:
        self._new_pairs = 0
        self._coverage_before = self.collector.coverage
        return super().begin_step(action)

    # ------------------------------------------------------------------ messages
    def on_odometry(self, increment: OdometryIncrement) -> None:
        self.sync.add_odometry(increment)

    def on_detection(self, detection: CameraDetection, result: UpdateResult | None) -> None:
        if detection.camera_id != self.target or not detection.detected or self.collector.full:
            return
        pixel = np.asarray(detection.marker_pixel, dtype=np.float64)
        if not np.all(np.isfinite(pixel)):
            return
        # The robot's estimated position at the frame's stamp, carried back with the odometry.
        estimate = self.filter.estimate().mean
        then = self.sync.pose_at(detection.stamp, estimate) if self.sync.latest_stamp is not None else estimate
        if self.collector.offer(then[:2], pixel, detection.stamp):
            self._new_pairs += 1
            (ox, oy), side = raster_window(self.scenario.grid)
            size = self._pair_view.shape[0]
            col = int(np.clip((then[0] - ox) * size / side, 0, size - 1))
            row = int(np.clip((then[1] - oy) * size / side, 0, size - 1))
            self._pair_view[row, col] = 255

    def _refresh_belief(self, summary: BeliefSummary | None = None) -> None:
        super()._refresh_belief(summary)
        if self.collector.full and not self.calibrated and self.calibration_failed is None:
            self._calibrate()

    def _calibrate(self) -> None:
        """Tsai's coplanar calibration of the kept pairs, scored against the truth."""
        from filters.cameras import CalibratedCamera

        constants = data_sheet_constants(self.world.cameras[self.target].spec.intrinsics)
        try:
            calibration = self.collector.calibrate(constants)
            model = CalibratedCamera(
                self.target, calibration, self.scenario.grid, self.marker_height, PROVISIONAL_SIGMA, PROVISIONAL_P_D
            )
        except (CalibrationInputError, ValueError) as exc:
            self.calibration_failed = str(exc)
            return
        self.calibrated = True
        self.reprojection_rms_px = float(calibration.rms_px)
        self.floor_rms_m = self._score(model)

    def _score(self, model: Any) -> float:
        """RMS floor error (m) of the model over the camera's true view (truth: scoring only)."""
        true = self.world.cameras[self.target].true_camera
        grid = self.scenario.grid
        rc = np.argwhere(self._true_views[self.target])
        stride = max(1, round(0.1 / grid.resolution))
        rc = rc[(rc[:, 0] % stride == 0) & (rc[:, 1] % stride == 0)]
        xy = grid.cell_to_world(rc)
        pixels = true.project(np.c_[xy, np.full(len(xy), self.marker_height)])
        err = np.hypot(*(model.pixel_to_world(pixels) - xy).T)
        err = err[np.isfinite(err)]
        return float(np.sqrt(np.mean(err**2))) if err.size else math.inf

    # ------------------------------------------------------------------ scoring
    def _is_success(self) -> bool:
        target = self.config["calibration"]["floor_rms_target_m"]
        return bool(self.calibrated and self.floor_rms_m is not None and self.floor_rms_m <= target)

    def _is_terminated(self) -> bool:
        self.lost = self.pose_errors()[0] > self.config["calibration"]["lost_m"]
        return bool(self.calibrated or self.calibration_failed is not None or self.lost)

    def _reward_terms(self, entropy_before: float, terminated: bool) -> dict[str, float]:
        r = self.config["reward"]
        cal = self.config["calibration"]
        quality = 0.0
        if self.calibrated and terminated and self.floor_rms_m is not None:
            quality = min(1.0, cal["floor_rms_target_m"] / max(self.floor_rms_m, 1e-9))
        return {
            "pair": r["pair"] * self._new_pairs,
            "coverage": r["coverage"] * (self.collector.coverage - self._coverage_before),
            "quality": r["quality"] * quality,
            "lost": -r["lost"] * float(self.lost),
            "collision": -r["collision"] * float(self.collided),
            "step_cost": -r["step_cost"],
            "entropy": r["entropy"] * (entropy_before - self.entropy),
            "success": r["success"] * float(terminated and self._is_success()),
        }

    def _task_info(self) -> dict[str, Any]:
        return {
            "camera": self.target,
            "pairs": self.collector.n,
            "image_coverage": self.collector.coverage,
            "calibrated": self.calibrated,
            "floor_rms_m": self.floor_rms_m,
            "reprojection_rms_px": self.reprojection_rms_px,
            "lost": self.lost,
        }

    # ------------------------------------------------------------------ observation
    def task_vector_size(self) -> int:
        cols, rows = COVERAGE_GRID
        return self.config["cameras"]["max_cameras"] + 1 + rows * cols + 2

    def task_vector(self) -> NDArray[np.float32]:
        cal = self.config["calibration"]
        cols, rows = COVERAGE_GRID
        out = np.zeros(self.task_vector_size(), dtype=np.float32)
        m = self.config["cameras"]["max_cameras"]
        out[self.camera_ids.index(self.target)] = 1.0
        out[m] = self.collector.n / cal["pairs"]
        out[m + 1 : m + 1 + rows * cols] = self.collector.cell_counts.reshape(-1) / max(cal["pairs"] / (rows * cols), 1)
        if self.collector.n:
            last = self.collector.world[-1]
            gap = math.hypot(self.estimate_mean[0] - last[0], self.estimate_mean[1] - last[1])
            out[m + 1 + rows * cols] = gap / cal["min_spacing_m"]
        else:
            out[m + 1 + rows * cols] = 1.0
        out[m + 2 + rows * cols] = self.spread / cal["lost_m"]
        return np.clip(out, 0.0, 1.0)

    def view_channel(self, size: int) -> NDArray[np.uint8] | None:
        return self._pair_view
