"""Rendering of a coopmcl env (HighwayEnv's ``graphics.py`` pattern: its own module).

``render_mode="rgb_array"`` returns an RGB uint8 frame, drawn with OpenCV (fast, no display):

* the map (free white, walls dark, unknown grey), ``render.pixels_per_metre`` px per metre;
* each camera's visible floor *as the robot's calibrated model says* (a coloured tint), the
  camera (a square; filled when it saw the marker in its latest frame) and, after a positive
  detection, a line from the camera to where its model puts the robot;
* people (grey discs; truth);
* the particles, coloured by weight (dark blue → yellow);
* the laser endpoints, cast from the true pose (orange);
* the true pose (green disc and heading), the estimate (red, heading and 2σ covariance ellipse);
* a header: time, entropy, pose error, spread, reward and collisions, then the last action and
  the velocity command it gave; and, with ``render.camera_insets``,
  each camera's image below the map: the frame the robot received in image mode, or a
  noise-free rendering of the current scene in geometric mode (for display only).

``render_mode="human"`` shows the same frames in a matplotlib window, which needs a display
(``DISPLAY``/``WAYLAND_DISPLAY`` on Linux) and an interactive matplotlib backend; without one,
``render()`` raises ``RuntimeError`` saying so — use ``"rgb_array"`` and save the frames instead.

Frames have an even width and height (padded white), as H.264 encoders with 4:2:0 chroma need.
"""

from __future__ import annotations

import math
import os
import sys
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from coopmcl_env.envs.base import CoopMCLEnv

_CAMERA_COLOURS = [(66, 135, 245), (245, 130, 48), (60, 180, 75), (145, 30, 180)]  # RGB
_STATUS_H = 38
_INSET_H = 120
_SQUARE_COLS = np.array([[0], [1], [0], [1]])  # a particle's 2×2 px square: column and row offsets
_SQUARE_ROWS = np.array([[0], [0], [1], [1]])


def describe_action(action: Any) -> str:
    """An action as a short text: an index as is, a vector with two decimals."""
    values = np.asarray(action)
    if values.ndim == 0:
        item = values.item()
        return f"{item:.2f}" if isinstance(item, float) else str(item)
    return np.array2string(values.astype(np.float64).ravel(), precision=2, separator=" ", suppress_small=True)


class Renderer:
    """Draws frames of one env. What does not change over its episodes (the map, the cameras'
    calibrated views, the white margins) is drawn once into a background frame; each frame
    starts as a copy of it and gets the moving parts drawn on top."""

    def __init__(self, env: CoopMCLEnv) -> None:
        self.env = env
        grid = env.scenario.grid
        self.ppm = float(env.config["render"]["pixels_per_metre"])
        self.insets = bool(env.config["render"]["camera_insets"]) and bool(env.camera_ids)
        self.origin = grid.origin
        self.height_m = grid.height_m
        scale = self.ppm * grid.resolution
        self.map_w = max(1, round(grid.shape[1] * scale))
        self.map_h = max(1, round(grid.shape[0] * scale))
        base = np.full((*grid.shape, 3), 160, dtype=np.uint8)
        base[grid.free] = 250
        base[grid.occupied] = 40
        base = cv2.resize(base[::-1], (self.map_w, self.map_h), interpolation=cv2.INTER_NEAREST)
        for k, model in enumerate(env.robot_cameras.values()):
            region = getattr(model, "visible_region", None)
            if region is None:
                rc = np.argwhere(grid.free)
                region = np.zeros(grid.shape, dtype=bool)
                region[tuple(rc[np.asarray(model.sees(grid.cell_to_world(rc)), dtype=bool)].T)] = True
            mask = cv2.resize(
                np.asarray(region, dtype=np.uint8)[::-1], (self.map_w, self.map_h), interpolation=cv2.INTER_NEAREST
            ).astype(bool)
            colour = np.array(_CAMERA_COLOURS[k % len(_CAMERA_COLOURS)], dtype=np.float32)
            base[mask] = (0.7 * base[mask] + 0.3 * colour).astype(np.uint8)
        self.width = self.map_w
        n = len(env.camera_ids)
        self.inset_w = min(160, self.width // max(n, 1)) if self.insets else 0
        self.inset_h = round(self.inset_w * 0.75) if self.insets else 0
        self.height = _STATUS_H + self.map_h + (self.inset_h + 4 if self.insets else 0)
        self.width += self.width % 2
        self.height += self.height % 2
        self.background = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
        """The whole frame's static part: white margins and header, the map with the views."""
        self.background[_STATUS_H : _STATUS_H + self.map_h, : self.map_w] = base
        lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_VIRIDIS)[:, 0, ::-1]
        self.lut = np.ascontiguousarray(lut)
        self._figure: Any = None

    # ------------------------------------------------------------------ coordinates
    def to_px(self, xy: NDArray[np.float64]) -> NDArray[np.int64]:
        """(…, 2) map metres → (…, 2) integer (col, row) pixels of the map area."""
        xy = np.asarray(xy, dtype=np.float64)
        col = (xy[..., 0] - self.origin[0]) * self.ppm
        row = (self.height_m - (xy[..., 1] - self.origin[1])) * self.ppm
        return np.stack([col, row], axis=-1).round().astype(np.int64)

    # ------------------------------------------------------------------ drawing
    def frame(self) -> NDArray[np.uint8]:
        """The current frame, (height, width, 3) RGB uint8, a new array each call."""
        env = self.env
        canvas = self.background.copy()
        img = canvas[_STATUS_H : _STATUS_H + self.map_h, : self.map_w]  # the map area, drawn in place
        people = env.world.people_state()
        self._draw_people(img, people[0], people[1])
        self._draw_particles(img)
        self._draw_laser(img)
        self._draw_cameras(img)
        self._draw_pose(img, env.world.true_pose, (0, 160, 0), None)
        self._draw_pose(img, env.estimate_mean, (220, 0, 0), env.estimate_cov)
        self._draw_status(canvas)
        if self.insets:
            self._draw_insets(canvas, people)
        return canvas

    def _draw_people(self, img: NDArray[np.uint8], xy: NDArray[np.float64], radii: NDArray[np.float64]) -> None:
        for (c, r), radius in zip(self.to_px(xy).reshape(-1, 2), radii, strict=True):
            cv2.circle(img, (int(c), int(r)), max(2, round(radius * self.ppm)), (120, 120, 120), -1, cv2.LINE_AA)

    def _draw_particles(self, img: NDArray[np.uint8]) -> None:
        """Each particle a 2×2 px square coloured by its weight, in one scatter into the image
        (heavier particles written last, so on top)."""
        f = self.env.filter
        px = self.to_px(f.poses[:, :2])
        w = f.weights
        level = np.clip(np.rint(255.0 * w / max(float(w.max()), 1e-300)), 0, 255).astype(np.intp)
        order = np.argsort(level, kind="stable")
        cols = (px[order, 0][None, :] + _SQUARE_COLS).ravel()  # the square's four pixels, offset by offset
        rows = (px[order, 1][None, :] + _SQUARE_ROWS).ravel()
        colours = np.tile(self.lut[level[order]], (len(_SQUARE_COLS), 1))
        h, wd = img.shape[:2]
        ok = (cols >= 0) & (cols < wd) & (rows >= 0) & (rows < h)
        img[rows[ok], cols[ok]] = colours[ok]

    def _draw_laser(self, img: NDArray[np.uint8]) -> None:
        scan = self.env.last_scan
        if scan is None:
            return
        pose = self.env.world.true_pose
        hit = scan.ranges < scan.range_max
        angles = pose[2] + scan.angles[hit]
        ends = pose[:2] + scan.ranges[hit, None] * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        px = self.to_px(ends)
        h, w = img.shape[:2]
        ok = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        img[px[ok, 1], px[ok, 0]] = (255, 140, 0)

    def _draw_cameras(self, img: NDArray[np.uint8]) -> None:
        env = self.env
        for k, cid in enumerate(env.camera_ids):
            colour = _CAMERA_COLOURS[k % len(_CAMERA_COLOURS)]
            model = env.robot_cameras.get(cid)
            centre = getattr(getattr(model, "camera", None), "centre", None) if model is not None else None
            if centre is None:  # a camera the robot has not calibrated: where it hangs
                centre = env.world.cameras[cid].spec.position
            c, r = self.to_px(np.asarray(centre[:2]))
            filled = -1 if env.robot.detected[k] else 2
            cv2.rectangle(img, (int(c) - 5, int(r) - 5), (int(c) + 5, int(r) + 5), colour, filled)
            cv2.putText(img, cid, (int(c) + 7, int(r) + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
            pixel = env.robot.last_pixel.get(cid)
            if env.robot.detected[k] and model is not None and pixel is not None:
                where = np.asarray(model.pixel_to_world(pixel), dtype=np.float64).reshape(-1)
                if np.all(np.isfinite(where)):
                    q = self.to_px(where)
                    cv2.line(img, (int(c), int(r)), (int(q[0]), int(q[1])), colour, 1, cv2.LINE_AA)
                    cv2.drawMarker(img, (int(q[0]), int(q[1])), colour, cv2.MARKER_CROSS, 12, 2)

    def _draw_pose(
        self,
        img: NDArray[np.uint8],
        pose: NDArray[np.float64],
        colour: tuple[int, int, int],
        cov: NDArray[np.float64] | None,
    ) -> None:
        c, r = (int(v) for v in self.to_px(pose[:2]))
        radius = max(3, round(0.25 * self.ppm))
        if cov is not None:
            values, vectors = np.linalg.eigh(cov[:2, :2])
            values = np.sqrt(np.maximum(values, 0.0)) * 2.0 * self.ppm
            angle = -math.degrees(math.atan2(vectors[1, 1], vectors[0, 1]))
            axes = (min(int(values[1]), 4000), min(int(values[0]), 4000))
            cv2.ellipse(img, (c, r), axes, angle, 0, 360, colour, 1, cv2.LINE_AA)
            cv2.circle(img, (c, r), radius, colour, 2, cv2.LINE_AA)
        else:
            cv2.circle(img, (c, r), radius, colour, -1, cv2.LINE_AA)
        tip = (c + round(2 * radius * math.cos(pose[2])), r - round(2 * radius * math.sin(pose[2])))
        cv2.line(img, (c, r), tip, colour, 2, cv2.LINE_AA)

    def _draw_status(self, canvas: NDArray[np.uint8]) -> None:
        env = self.env
        err, heading = env.pose_errors()
        reward = sum(env.last_reward_terms.values()) if env.last_reward_terms else 0.0
        text = (
            f"t {env.time:5.1f} s  H {env.entropy:6.2f}  err {err:5.2f} m {math.degrees(heading):5.1f} deg  "
            f"spread {env.spread:5.2f} m  r {reward:+.3f}  coll {env.collisions}"
        )
        cv2.putText(canvas, text, (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        v, w = env.last_command
        action = "-" if env.last_action is None else describe_action(env.last_action)
        text = f"action {action}  ->  v {v:+.2f} m/s  w {w:+.2f} rad/s  step {env.steps}"
        cv2.putText(canvas, text, (4, 32), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)

    def _draw_insets(
        self, canvas: NDArray[np.uint8], people: tuple[NDArray[np.float64], NDArray[np.float64], Any, Any]
    ) -> None:
        env = self.env
        top = _STATUS_H + self.map_h + 2
        for k, cid in enumerate(env.camera_ids):
            x0 = k * (self.inset_w + 4)
            if x0 + self.inset_w > self.width:
                break
            image = env.robot.last_frames.get(cid)
            if image is None or env.config["cameras"]["mode"] != "image":
                xy, radii, heights, colours = people
                image = env.world.cameras[cid].render(
                    env.world.true_pose, xy, radii, heights, colours, stamp=env.time, rng=None
                )
            small = cv2.resize(image, (self.inset_w, self.inset_h), interpolation=cv2.INTER_AREA)
            cv2.cvtColor(small, cv2.COLOR_BGR2RGB, dst=canvas[top : top + self.inset_h, x0 : x0 + self.inset_w])
            colour = _CAMERA_COLOURS[k % len(_CAMERA_COLOURS)]
            cv2.putText(canvas, cid, (x0 + 3, top + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)

    # ------------------------------------------------------------------ human mode
    def show(self, frame: NDArray[np.uint8]) -> None:
        """Show a frame in a matplotlib window (``render_mode="human"``)."""
        if self._figure is None:
            if sys.platform.startswith("linux") and not (
                os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
            ):
                raise RuntimeError(
                    "render_mode='human' needs a display (DISPLAY or WAYLAND_DISPLAY is not set); use "
                    "render_mode='rgb_array' and save or stream the frames instead"
                )
            import matplotlib.pyplot as plt

            if plt.get_backend().lower() in ("agg", "pdf", "svg", "ps", "cairo", "template"):
                raise RuntimeError(
                    f"render_mode='human' needs an interactive matplotlib backend, the current one is "
                    f"{plt.get_backend()!r} (set MPLBACKEND, e.g. TkAgg or QtAgg)"
                )
            plt.ion()
            fig, ax = plt.subplots(figsize=(self.width / 100, self.height / 100), dpi=100)
            ax.set_axis_off()
            self._figure = (plt, fig, ax.imshow(frame))
            fig.tight_layout(pad=0)
        plt, fig, image = self._figure
        image.set_data(frame)
        fig.canvas.draw_idle()
        plt.pause(1.0 / self.env.metadata["render_fps"])

    def close(self) -> None:
        if self._figure is not None:
            plt, fig, _ = self._figure
            plt.close(fig)
            self._figure = None
